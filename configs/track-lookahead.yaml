# Tracking with lookahead: the whole-body tracker plans by predictive sampling (8 candidate target
# shifts rolled 1.2 s ahead, replanned every 0.05 s). On the embedded test split it holds 98% of the
# clips on SMPL (95% at seed 1; the reactive default 70%), at about 30 times its cost, so the
# loop's specs keep the reactive tracker and this spec is for tracking real or generated clips you
# want to keep. Its rollouts step the physics at 360 Hz, not the plant's 480: on SMPL they hold the
# same clips at seeds 0 and 1 in two thirds of the time (README, "Bodies, retargeting and tracking").
#   physmodpo track default --split test --spec configs/track-lookahead.yaml --workers 2 --out runs/track-la
name: track-lookahead
seed: 0
embodiment: {name: smpl}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 8, lookahead_physics_hz: 360}}
