# Tracking with lookahead: the whole-body tracker plans by predictive sampling (8 candidate target
# shifts rolled 1.2 s ahead, replanned every 0.05 s), and its joint QP also tracks the reference's
# angular momentum about the centre of mass (w_angmom: 10). On the embedded test split it holds
# 98% of the clips on SMPL (44, 43 and 43 of 44 at sampling seeds 0 to 2, 3.8 to 3.9 cm mean
# error; without the angular-momentum task 43, 42 and 43 at 3.6 to 3.9 cm; the reactive default
# 75%), and 96% of the 51 clips with DeepMimic's at seeds 0 and 1 and 94% at seed 2 (49, 49, 48,
# against 48, 47, 49 without it: DeepMimic's kick is held or lost by the seed either way), at
# about 30 to 40 times the reactive cost, so the loop's specs keep the reactive tracker and this
# spec is for tracking real or generated clips you want to keep. The robots gain nothing from
# the task (at seed 0 the G1 and H1 hold as many of the 51 clips, at seed 1 the G1 one fewer),
# so their specs leave it off.
# Its rollouts step the physics at the plant's rate (the default), where the kept plan's rollout
# is continued rather than redone: that is faster than rollouts at 360 Hz (which cannot be
# continued) and tracks the same clips (README, "Bodies, retargeting and tracking").
#   physmodpo track default --split test --spec configs/track-lookahead.yaml --workers 2 --out runs/track-la
name: track-lookahead
seed: 0
embodiment: {name: smpl}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 8, w_angmom: 10}}
