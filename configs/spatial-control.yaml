# The paper's spatial-control protocol (section 4): OmniControl-style generator, cross control,
# rewards {track, slide, m2t, control}, dominance, K = 12, 3 rounds, beta = 20, lambda_SFT = 2.
# Sized for a CPU: 48 training prompts of at most 4 s and 300 optimiser steps of 16 pairs per round
# (the paper: all of HumanML3D's training prompts, batch 64, 4000 steps, 200 warm-up).
# max_epochs 25 caps each round at 25 passes over its pairs (10-15 pairs here: 15-20 steps, the
# warm-up cut in proportion): with the full 300 steps (about 370 passes) the generator degraded
# every round (tracker success on the training prompts 11% -> 6% -> 1%, test success 0.11 -> 0.00);
# capped, it still loses tracker success (11% -> 9% -> 7%; test 0.11 -> 0.02) while jerk falls.
name: spatial-control
seed: 0
embodiment: {name: smpl}
generator: {name: omnicontrol}
tracker: {name: mujoco-wbc}
rewards:
  - {name: track}
  - {name: slide}
  - {name: m2t}
  - {name: control}
selector: {name: dominance}
data: {train_split: train, n_prompts: 48, max_frames: 120, control_density: 0.25}
training: {rounds: 3, k: 12, beta: 20.0, lambda_sft: 2.0, batch_size: 16, lr: 1.0e-5, steps: 300, max_epochs: 25, warmup_steps: 30, sample_steps: 20}
evaluation: {split: test, batch_size: 32, diversity_pairs: 300, success_threshold: 0.5, videos: 3}
