"""Helpers for the data tests: synthetic BVH files on an SMPL-proportioned skeleton."""

from __future__ import annotations

import numpy as np

from physmodpo_core.skeleton import SMPL_TO_WORLD, smpl_skeleton

CMU_UNIT = 0.0254 / 0.45

MB_NAMES = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "LowerBack",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine1", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
    "left_hand": "LeftFingerBase", "right_hand": "RightFingerBase",
}
MAX_NAMES = {
    "pelvis": "Hips", "left_hip": "LeftHip", "right_hip": "RightHip", "spine1": "Chest",
    "left_knee": "LeftKnee", "right_knee": "RightKnee", "spine2": "Chest2", "left_ankle": "LeftAnkle",
    "right_ankle": "RightAnkle", "spine3": "Chest3", "left_foot": "LeftToe", "right_foot": "RightToe",
    "neck": "Neck", "left_collar": "LeftCollar", "right_collar": "RightCollar", "head": "Head",
    "left_shoulder": "LeftShoulder", "right_shoulder": "RightShoulder", "left_elbow": "LeftElbow",
    "right_elbow": "RightElbow", "left_wrist": "LeftWrist", "right_wrist": "RightWrist",
    "left_hand": "LeftFingers", "right_hand": "RightFingers",
}


def synth_bvh(names: dict, n_frames: int = 8, fps: float = 120.0, seed: int = 0, unit: float = CMU_UNIT,
              amplitude: float = 0.3, order: str = "ZXY") -> tuple[str, np.ndarray]:
    """A BVH (Y up, SMPL-native axes) of the SMPL skeleton with random smooth rotations.

    Returns the text and the rotation angles used (F, J, 3) degrees.
    """
    sk = smpl_skeleton()
    native = sk.offsets @ SMPL_TO_WORLD  # world -> SMPL axes (x left, y up, z forward)
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    phase = rng.uniform(0, 2 * np.pi, (sk.n_joints, 3))
    ang = amplitude * np.sin(2 * np.pi * 1.0 * t[:, None, None] + phase[None]) * 57.29578
    root = np.stack([0.3 * t, np.full_like(t, 0.95), 0.8 * t], -1) / unit
    lines = ["HIERARCHY"]
    children = {j: [c for c in range(sk.n_joints) if sk.parents[c] == j] for j in range(sk.n_joints)}
    chan = " ".join(f"{a}rotation" for a in order)

    def emit(j: int, depth: int) -> None:
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {names[sk.joint_names[j]]}")
        lines.append(f"{ind}{{")
        off = np.zeros(3) if j == 0 else native[j] / unit
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if j == 0:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {chan}")
        else:
            lines.append(f"{ind}  CHANNELS 3 {chan}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET 0.0 1.0 0.0")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    order_idx = {"X": 0, "Y": 1, "Z": 2}
    lines += ["MOTION", f"Frames: {n_frames}", f"Frame Time: {1.0 / fps:.8f}"]
    # file order of joints = DFS order of emit
    dfs: list[int] = []

    def walk(j: int) -> None:
        dfs.append(j)
        for c in children[j]:
            walk(c)

    walk(0)
    for f in range(n_frames):
        vals = list(root[f])
        for j in dfs:
            vals += [ang[f, j, order_idx[a]] for a in order]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n", ang


SMALL_BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Leg
  {
    OFFSET 0 -10 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    End Site
    {
      OFFSET 0 -5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 0 0 0 0 0 0
1 2 3 90 0 0 90 0 0
"""
