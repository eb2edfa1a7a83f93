# Tracking with lookahead: the whole-body tracker plans by predictive sampling (8 candidate target
# shifts rolled 1.2 s ahead, replanned every 0.05 s). On the embedded test split it holds 95% of the
# clips on SMPL (the reactive default 66%), at 50 to 100 times its cost, so the loop's specs keep
# the reactive tracker and this spec is for tracking real or generated clips you want to keep.
#   physmodpo track default --split test --spec configs/track-lookahead.yaml --workers 2 --out runs/track-la
name: track-lookahead
seed: 0
embodiment: {name: smpl}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 8}}
