"""The rotation-based SMPL feature representation that generators work in.

One frame of an SMPL motion becomes a vector of ``D = 223`` numbers:

============  =====  ===========================================================
slice         size   meaning
============  =====  ===========================================================
root_pos      3      pelvis position, world frame (Z up), metres
root_rot      6      pelvis world orientation, 6D (first two matrix columns)
local_rot     138    23 local joint rotations (joints 1..23), 6D each
positions     72     24 joint positions relative to the pelvis's ground point
                     ``(x - root_x, y - root_y, z)``, world axes, metres
contacts      4      left ankle, left foot, right ankle, right foot in contact (0/1)
============  =====  ===========================================================

Why this choice: absolute root position and global joint positions make
spatial control (targets in world coordinates) a direct read-out, the 6D
rotations (Zhou et al.) are continuous and decode exactly through forward
kinematics, and the contacts let a model learn where feet must stay planted.
The positions block is redundant with the rotations; decoding uses the
rotations (:func:`decode`), and :func:`positions_t` gives differentiable FK
positions from a feature tensor for guidance and losses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import matrix_to_6d, matrix_to_quat, quat_to_matrix, sixd_to_matrix, sixd_to_matrix_t
from .skeleton import Skeleton, fk_torch, smpl_skeleton
from .types import CANONICAL_FPS, Motion, MotionError

__all__ = ["LAYOUT", "FEATURE_DIM", "CONTACT_JOINTS", "foot_contacts", "encode", "decode", "positions_t",
           "Normalizer"]

#: joints whose floor contact is encoded, in order.
CONTACT_JOINTS = ("left_ankle", "left_foot", "right_ankle", "right_foot")
#: height above the floor under which a contact joint may be in contact (ankle, toe), metres.
CONTACT_HEIGHT = {"left_ankle": 0.14, "left_foot": 0.08, "right_ankle": 0.14, "right_foot": 0.08}
#: horizontal speed under which a low joint counts as planted, m/s.
CONTACT_SPEED = 0.35

_J = 24
LAYOUT = {
    "root_pos": slice(0, 3),
    "root_rot": slice(3, 9),
    "local_rot": slice(9, 9 + 23 * 6),
    "positions": slice(147, 147 + _J * 3),
    "contacts": slice(219, 223),
}
FEATURE_DIM = 223


def foot_contacts(positions: np.ndarray, fps: float, skeleton: Skeleton | None = None) -> np.ndarray:
    """(T, 4) contact flags for :data:`CONTACT_JOINTS` from joint positions (T, J, 3).

    A joint is in contact when it is low (:data:`CONTACT_HEIGHT`) and its
    horizontal speed (central differences) is under :data:`CONTACT_SPEED`.
    """
    skeleton = skeleton or smpl_skeleton()
    idx = [skeleton.index(n) for n in CONTACT_JOINTS]
    p = np.asarray(positions)[:, idx]
    if p.shape[0] > 1:
        v = np.gradient(p[..., :2], axis=0) * fps
        speed = np.linalg.norm(v, axis=-1)
    else:
        speed = np.zeros(p.shape[:2])
    h = np.array([CONTACT_HEIGHT[n] for n in CONTACT_JOINTS])
    return ((p[..., 2] < h) & (speed < CONTACT_SPEED)).astype(np.float32)


def encode(motion: Motion) -> np.ndarray:
    """Features (T, 223) float32 of an SMPL motion (resampled to 30 fps first if needed)."""
    skel = smpl_skeleton()
    if not motion.skeleton.same_as(skel):
        raise MotionError(f"motion {motion.name!r}: the SMPL representation needs the SMPL skeleton, "
                          f"got {motion.skeleton.name!r}")
    if abs(motion.fps - CANONICAL_FPS) > 1e-6:
        motion = motion.resample(CANONICAL_FPS)
    mats = quat_to_matrix(motion.rotations)
    pos = motion.positions
    rel = pos.copy()
    rel[..., :2] -= motion.root_pos[:, None, :2]
    t = motion.n_frames
    out = np.concatenate([
        motion.root_pos,
        matrix_to_6d(mats[:, 0]),
        matrix_to_6d(mats[:, 1:]).reshape(t, -1),
        rel.reshape(t, -1),
        foot_contacts(pos, motion.fps, skel),
    ], axis=-1)
    return out.astype(np.float32)


def decode(features: np.ndarray, fps: float = CANONICAL_FPS, name: str = "", meta: dict | None = None) -> Motion:
    """An SMPL :class:`Motion` from features (T, 223); uses root and rotation channels."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != FEATURE_DIM:
        raise MotionError(f"features must have shape (T, {FEATURE_DIM}), got {f.shape}")
    t = f.shape[0]
    rot6 = np.concatenate([f[:, LAYOUT["root_rot"]][:, None], f[:, LAYOUT["local_rot"]].reshape(t, 23, 6)], axis=1)
    quats = matrix_to_quat(sixd_to_matrix(rot6))
    return Motion(smpl_skeleton(), fps, f[:, LAYOUT["root_pos"]], quats, name=name, meta=meta or {})


def positions_t(features, skeleton: Skeleton | None = None):
    """Differentiable FK joint positions (..., T, 24, 3) from a feature tensor (..., T, 223)."""
    import torch

    skeleton = skeleton or smpl_skeleton()
    lead = features.shape[:-1]
    rot6 = torch.cat([features[..., LAYOUT["root_rot"]].unsqueeze(-2),
                      features[..., LAYOUT["local_rot"]].reshape(*lead, 23, 6)], dim=-2)
    pos, _ = fk_torch(skeleton, features[..., LAYOUT["root_pos"]], sixd_to_matrix_t(rot6))
    return pos


@dataclass
class Normalizer:
    """Per-feature mean and standard deviation (std floored so constant features stay finite)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, features: list[np.ndarray] | np.ndarray, min_std: float = 1e-2) -> "Normalizer":
        x = np.concatenate(list(features), axis=0) if isinstance(features, list) else np.asarray(features)
        x = x.reshape(-1, x.shape[-1]).astype(np.float64)
        return cls(x.mean(0).astype(np.float32), np.maximum(x.std(0), min_std).astype(np.float32))

    def normalize(self, x):
        return (x - self.mean) / self.std

    def denormalize(self, x):
        return x * self.std + self.mean

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean, "std": self.std}
