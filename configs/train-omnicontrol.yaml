# Train the omnicontrol generator from scratch on the embedded train split ("cross" setting).
#   OMP_NUM_THREADS=1 nice -n 5 physmodpo train generator configs/train-omnicontrol.yaml \
#       --out data/models/omnicontrol.safetensors --threads 1 --max-minutes 21
# (the shipped checkpoint lives in data/models/, the physmodpo_data package folder).
name: train-omnicontrol
description: omnicontrol from scratch, cross control (random joint subsets and densities), windows of 40..196 frames
seed: 0
generator:
  name: omnicontrol
  params: {checkpoint: none, width: 192, layers: 4, heads: 4, ff: 384, control_width: 64, control_ff: 128, patch: 2,
           dropout: 0.0, text_drop: 0.1, p_no_control: 0.25, x0_smooth: 1.25}
data: {dataset: default, train_split: train, max_frames: 196}
training: {lr: 3.0e-4, weight_decay: 0.01, batch_size: 16, steps: 2600, warmup_steps: 150, grad_clip: 1.0}
