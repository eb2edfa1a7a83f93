# Tracking with lookahead: the whole-body tracker plans by predictive sampling (8 candidate target
# shifts rolled 1.2 s ahead, replanned every 0.05 s). On the embedded test split it holds 98% of the
# clips on SMPL (95% at seed 1; the reactive default 75%), at about 35 times its cost, so the
# loop's specs keep the reactive tracker and this spec is for tracking real or generated clips you
# want to keep. Its rollouts step the physics at the plant's rate (the default), where the kept
# plan's rollout is continued rather than redone: that is faster than rollouts at 360 Hz (which
# cannot be continued) and tracks the same clips (README, "Bodies, retargeting and tracking").
#   physmodpo track default --split test --spec configs/track-lookahead.yaml --workers 2 --out runs/track-la
name: track-lookahead
seed: 0
embodiment: {name: smpl}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 8}}
