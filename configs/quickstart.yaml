# One PhysMoDPO round, end to end on the CPU in a few minutes: README's main command runs it.
# Text-to-motion with the streaming motionstreamer generator (only its diffusion head trains):
# 24 training prompts, K = 4 candidates each, tracked in MuJoCo, scored with {track, slide, m2t},
# paired by strict dominance; then the table after tracking on the whole test split.
# (The spatial-control loop with omnicontrol is configs/spatial-control.yaml; its shipped model's
# samples rarely survive tracking yet, so it gives few pairs: see README.)
name: quickstart
description: one round, 24 training prompts, K = 4, motionstreamer head-only DPO, evaluated on the embedded test split
seed: 0
embodiment: {name: smpl}
generator: {name: motionstreamer}
tracker: {name: mujoco-wbc}
rewards:
  - {name: track}
  - {name: slide}
  - {name: m2t}
selector: {name: dominance}
data: {train_split: train, n_prompts: 24, max_frames: 120, control_density: 0.0}
training: {rounds: 1, k: 4, beta: 5.0, lambda_sft: 1.0, batch_size: 8, lr: 1.0e-5, steps: 60, warmup_steps: 6, train_params: head, sample_steps: 50}
evaluation: {split: test, rows: [real, base, sft, physmodpo], batch_size: 32, videos: 1}
