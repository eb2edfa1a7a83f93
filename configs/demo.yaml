# What runs today on a fresh clone: the SMPL body and the embedded motion capture.
name: demo
seed: 0
embodiment: {name: smpl}
data: {split: test, n_prompts: 4}
