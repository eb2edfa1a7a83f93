"""Kinematic skeletons and forward kinematics (numpy and torch).

A :class:`Skeleton` is a joint tree with fixed rest offsets. Every joint frame
is aligned with the world frame in the rest pose (the SMPL convention), so a
motion is fully described by the root position and one local rotation per
joint:

    R_world[j] = R_world[parent(j)] @ R_local[j]
    p[j]       = p[parent(j)] + R_world[parent(j)] @ offset[j]

The root's local rotation is its world orientation, and ``p[root]`` is the
given root position. The world is Z-up, X forward, Y left, in metres.

The SMPL skeleton file uses SMPL axes (x left, y up, z forward); it is turned
into the world frame by the proper rotation ``world = (z, x, y)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from .rotations import quat_to_matrix, quat_to_matrix_t

__all__ = ["Skeleton", "smpl_skeleton", "SMPL_TO_WORLD", "fk", "fk_torch", "SMPL_JOINTS"]

#: Rotation taking SMPL axes (x left, y up, z forward) to the world (X forward, Y left, Z up).
SMPL_TO_WORLD = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

SMPL_JOINTS = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree: names, parent indices (root first, parent before child) and rest offsets.

    ``offsets[j]`` is joint ``j``'s position relative to its parent in the rest
    pose, world axes, metres. ``offsets[root]`` is the root's rest position
    relative to the model origin (informational; FK places the root at the
    given root position).
    """

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if len(self.parents) != n or np.shape(self.offsets) != (n, 3):
            raise ValueError(f"skeleton {self.name!r}: names, parents and offsets disagree in length")
        if len(set(self.joint_names)) != n:
            raise ValueError(f"skeleton {self.name!r}: duplicate joint names")
        for j, p in enumerate(self.parents):
            if (j == 0) != (p < 0) or p >= j:
                raise ValueError(f"skeleton {self.name!r}: joint {self.joint_names[j]!r} has parent {p}; "
                                 "the root must come first and parents before children")
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=np.float64))
        self.offsets.setflags(write=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"skeleton {self.name!r} has no joint {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [c for c, p in enumerate(self.parents) if p == j]

    def bone_lengths(self) -> np.ndarray:
        """Length of the bone ending at each joint (0 for the root)."""
        lengths = np.linalg.norm(self.offsets, axis=-1)
        lengths[0] = 0.0
        return lengths

    def rest_positions(self) -> np.ndarray:
        """Joint positions (J, 3) in the rest pose with the root at the origin."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(1, self.n_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def same_as(self, other: "Skeleton") -> bool:
        if other is self:
            return True
        return (self.joint_names == other.joint_names and self.parents == other.parents
                and np.allclose(self.offsets, other.offsets, atol=1e-9))


@lru_cache(maxsize=1)
def smpl_skeleton() -> Skeleton:
    """The SMPL 24-joint tree with neutral rest offsets, in world axes (Z up)."""
    raw = json.loads(resources.files("physmodpo_core.assets").joinpath("smpl_skeleton.json").read_text())
    joints = sorted(raw["joints"], key=lambda j: j["index"])
    names = tuple(j["name"] for j in joints)
    if names != SMPL_JOINTS:
        raise ValueError("smpl_skeleton.json joint order differs from the SMPL order")
    offsets = np.array([j["offset"] for j in joints]) @ SMPL_TO_WORLD.T
    return Skeleton("smpl", names, tuple(int(j["parent"]) for j in joints), offsets)


def fk(skeleton: Skeleton, root_pos: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics in numpy.

    Args:
        root_pos: (..., 3) root positions.
        rotations: (..., J, 4) local quaternions (w, x, y, z) or (..., J, 3, 3) matrices.

    Returns:
        ``(positions (..., J, 3), world_rotations (..., J, 3, 3))``.
    """
    rot = np.asarray(rotations, dtype=np.float64)
    if rot.shape[-1] == 4:
        rot = quat_to_matrix(rot)
    if rot.shape[-3] != skeleton.n_joints:
        raise ValueError(f"rotations hold {rot.shape[-3]} joints, skeleton {skeleton.name!r} has {skeleton.n_joints}")
    root_pos = np.asarray(root_pos, dtype=np.float64)
    glob = np.empty_like(rot)
    pos = np.empty(rot.shape[:-2] + (3,))
    glob[..., 0, :, :] = rot[..., 0, :, :]
    pos[..., 0, :] = root_pos
    for j in range(1, skeleton.n_joints):
        p = skeleton.parents[j]
        glob[..., j, :, :] = glob[..., p, :, :] @ rot[..., j, :, :]
        pos[..., j, :] = pos[..., p, :] + glob[..., p, :, :] @ skeleton.offsets[j]
    return pos, glob


def fk_torch(skeleton: Skeleton, root_pos, rotations, offsets=None):
    """Differentiable, batched forward kinematics in torch.

    Args:
        root_pos: tensor (..., 3).
        rotations: tensor (..., J, 3, 3) local rotation matrices, or (..., J, 4) quaternions.
        offsets: optional tensor (J, 3) or (..., J, 3) replacing the skeleton's rest offsets
            (for fitting bone lengths).

    Returns:
        ``(positions (..., J, 3), world_rotations (..., J, 3, 3))``.
    """
    import torch

    if rotations.shape[-1] == 4:
        rotations = quat_to_matrix_t(rotations)
    if offsets is None:
        offsets = torch.tensor(np.array(skeleton.offsets), dtype=rotations.dtype, device=rotations.device)
    glob = [rotations[..., 0, :, :]]
    pos = [root_pos]
    for j in range(1, skeleton.n_joints):
        p = skeleton.parents[j]
        glob.append(glob[p] @ rotations[..., j, :, :])
        pos.append(pos[p] + (glob[p] @ offsets[..., j, :, None])[..., 0])
    return torch.stack(pos, dim=-2), torch.stack(glob, dim=-3)
