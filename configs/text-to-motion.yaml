# The paper's text-to-motion protocol: MotionStreamer, only the diffusion head trained,
# rewards {track, slide, m2t}, dominance, K = 12, beta = 5, lambda_SFT = 1, rows real / base / SFT / PhysMoDPO.
# Sized for a CPU: 64 training prompts of at most 4 s, 300 steps of 16 pairs at lr 1e-5 (the paper:
# every HumanML3D training prompt, batch 32, 5000 steps at lr 1e-6 with 500 warm-up).
# max_epochs 25 caps the round at 25 passes over its pairs (29 pairs: 46 steps); the full 300 steps
# (165 passes) collapsed the generator (success 0.07 against the base's 0.36; 40 steps: 0.30).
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
data: {train_split: train, n_prompts: 64, max_frames: 120, control_density: 0.0}
training: {rounds: 1, k: 12, beta: 5.0, lambda_sft: 1.0, batch_size: 16, lr: 1.0e-5, steps: 300, max_epochs: 25, warmup_steps: 30, train_params: head, sample_steps: 50}
evaluation: {split: test, rows: [real, base, sft, physmodpo], batch_size: 32, videos: 3}
