# Fine-tune the shipped omnicontrol checkpoint with MDM's geometric losses (FK positions, joint
# velocities, planted-foot speed) on top of the x0 loss; the shipped checkpoint was made this way:
#   OMP_NUM_THREADS=1 physmodpo train generator configs/finetune-omnicontrol.yaml \
#       --out runs/oc-geo/omnicontrol.safetensors --threads 1 --max-minutes 50
# then copied to data/models/omnicontrol.safetensors (+ .json). The x0 loss alone leaves the
# absolute root position jittering frame to frame by centimetres (its normalised error is small,
# its std is metres), which reads as jerk 800-1400 m/s^3 and feet sliding on most planted frames.
name: finetune-omnicontrol
seed: 1
generator:
  name: omnicontrol
  params: {checkpoint: "", w_fk: 0.5, w_vel: 0.01, w_foot: 0.02}
data: {dataset: default, train_split: train, max_frames: 196}
training: {lr: 1.0e-4, weight_decay: 0.01, batch_size: 16, steps: 6000, warmup_steps: 100, grad_clip: 1.0}
