# Train the motionstreamer generator from scratch on the embedded train split (Two-Forward training).
# It needs the TAE first (physmodpo train tae); then
#   OMP_NUM_THREADS=1 nice -n 5 physmodpo train generator configs/train-motionstreamer.yaml \
#       --out physmodpo_data/models/motionstreamer.safetensors --threads 1 --max-minutes 20
# (the shipped checkpoint lives in data/models/, the physmodpo_data package folder).
name: train-motionstreamer
description: motionstreamer from scratch, latent sequences of up to 256 frames, 10% blank texts
seed: 0
generator:
  name: motionstreamer
  params: {checkpoint: none, width: 192, layers: 4, heads: 4, ff: 384, dropout: 0.1, head_width: 128,
           head_blocks: 3, text_drop: 0.1, two_forward_share: 0.3, two_forward_steps: 4, head_repeats: 2}
data: {dataset: default, train_split: train, max_frames: 256}
training: {lr: 5.0e-4, weight_decay: 0.01, batch_size: 16, steps: 2400, warmup_steps: 100, grad_clip: 1.0}
