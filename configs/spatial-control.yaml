# The paper's spatial-control protocol (section 4): K = 12, 3 rounds, beta = 20, lambda_SFT = 2.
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
data: {split: test, train_split: train, control_density: 0.25}
training: {rounds: 3, k: 12, beta: 20.0, lambda_sft: 2.0, batch_size: 64, steps: 4000, warmup_steps: 200, sample_steps: 50}
evaluation: {split: test, batch_size: 32, diversity_pairs: 300, success_threshold: 0.5}
