# The paper's text-to-motion protocol: MotionStreamer, head-only DPO, rewards {track, slide, m2t},
# beta = 5, lambda_SFT = 1.
name: text-to-motion
seed: 0
embodiment: {name: smpl}
generator: {name: motionstreamer}
tracker: {name: mujoco-wbc}
rewards:
  - {name: track}
  - {name: slide}
  - {name: m2t}
selector: {name: dominance}
data: {split: test, train_split: train, control_density: 0.0}
training: {rounds: 1, k: 12, beta: 5.0, lambda_sft: 1.0, batch_size: 32, lr: 1.0e-6, steps: 5000, warmup_steps: 500, train_params: head}
evaluation: {split: test, rows: [real, base, sft, physmodpo], batch_size: 32}
