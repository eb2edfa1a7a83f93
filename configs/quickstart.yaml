# One PhysMoDPO round, end to end on the CPU, in a few minutes: README's main command runs it.
# 8 training prompts (train split, cross spatial control), K = 4 candidates each, evaluated after
# tracking on 8 test prompts against the real clips, the physics-only baseline, the base model and SFT.
name: quickstart
description: one round, 8 training prompts, K = 4, evaluated on 8 test prompts of the embedded Bandai-Namco data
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
data: {train_split: train, n_prompts: 8, max_frames: 120, control_density: 0.25}
training: {rounds: 1, k: 4, beta: 20.0, lambda_sft: 2.0, batch_size: 8, steps: 40, warmup_steps: 5, sample_steps: 20}
evaluation: {split: test, n_prompts: 8, batch_size: 8, videos: 1}
