# Tracking on the Unitree G1 with lookahead and 12 candidate plans per replanning instead of 8.
# On the embedded test split (44 clips, retargeted) the G1 held 40, 41, 40, 41 and 40 clips at
# sampling seeds 0 to 4 with 12 (91 to 93%; 3.9 to 4.3 cm mean error), and 42, 38, 39, 40 and 41
# with 8: about as many on average (40.4 against 40.0), but never under 90%, at about 1.3 times
# the cost (80 times its physics against 61).
# The H1 gained nothing from 12 (39 and 37 clips at seeds 0 and 1, against 36 and 39 with 8).
# (Those figures predate the retargeting's cart-table CoM shift; with it the G1 held 42 and 41 of
# the 44 at seeds 0 and 1 with 12, and 46 and 45 of the 51 clips with DeepMimic's; with the
# tracker's support shift too, the default now, 41 and 42 of the 44 and 45 and 46 of the 51: README.)
#   physmodpo track default --split test --spec configs/track-lookahead-g1.yaml --workers 2 --out runs/track-g1
name: track-lookahead-g1
seed: 0
embodiment: {name: unitree-g1}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 12}}
