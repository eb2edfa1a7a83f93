# The same spec in MuJoCo and in PyBullet: only the simulator changes.
# Run: physmodpo ablate configs/ablations/tracker.yaml (one run per variant, same seeds and prompts).
name: ablate-tracker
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
  tracker: [mujoco-wbc, pybullet-wbc]
