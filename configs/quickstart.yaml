# One PhysMoDPO round on a small prompt set, end to end on the CPU (the loop lands with issue 4).
name: quickstart
description: one round, 8 prompts, K = 4, on the embedded Bandai-Namco test split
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
data: {split: test, n_prompts: 8, max_frames: 120, control_density: 0.25}
training: {rounds: 1, k: 4, beta: 20.0, lambda_sft: 2.0, batch_size: 8, steps: 40, warmup_steps: 5, sample_steps: 20}
evaluation: {split: test, n_prompts: 8, batch_size: 8, videos: 1}
