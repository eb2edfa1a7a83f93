# The DPO temperature beta (paper: 20 best for spatial control; 50 hurt, 1 helped little).
# Run: physmodpo ablate configs/ablations/beta.yaml (one run per variant, same seeds and prompts).
name: ablate-beta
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
training: {rounds: 1, k: 8, beta: 20.0, lambda_sft: 2.0, batch_size: 16, steps: 200, max_epochs: 25, warmup_steps: 20, sample_steps: 20}
evaluation: {split: test, n_prompts: 0, batch_size: 32, rows: [base, physmodpo], videos: 0}
ablation:
  training.beta: [1.0, 5.0, 20.0, 50.0]
