# Tracking on the Unitree H1 with lookahead (8 candidate plans per replanning, 1.2 s ahead, every
# 0.05 s). On the embedded test split (44 clips, retargeted) the H1 held 39 of the 44 at sampling
# seeds 0 and 1 (89%; 5.3 cm mean error), every walk but none of the four runs and one of the two
# dashes, and 44 and 43 of the 51 clips with DeepMimic's (README, "Bodies, retargeting and
# tracking"); reactively 20. Twelve plans gained it nothing (39 and 37 of the 44 at seeds 0 and 1,
# before the support shifts), nor did the angular-momentum task of configs/track-lookahead.yaml.
#   physmodpo track default --split test --spec configs/track-lookahead-h1.yaml --workers 2 --out runs/track-h1
name: track-lookahead-h1
seed: 0
embodiment: {name: unitree-h1}
tracker: {name: mujoco-wbc, params: {lookahead_samples: 8}}
