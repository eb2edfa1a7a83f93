"""Spatial-control conditions from real clips, and the random masks "cross" training draws.

A spatial-control condition asks for a motion whose joints pass through given
global positions at given frames (OmniControl). :func:`make_conditions` builds them
from real clips: the targets are the clip's own joint positions, so a perfect
generator could meet them exactly.

The "cross" setting (OmniControl's cross-control evaluation, used by the paper)
controls a random, non-empty subset of :data:`CONTROL_JOINTS` per sample, the six
joints OmniControl controls: pelvis, both feet, head and both wrists.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .skeleton import SMPL_JOINTS
from .types import CANONICAL_FPS, Condition, Motion, MotionError

__all__ = ["CONTROL_JOINTS", "joint_indices", "sample_mask", "sample_training_mask", "make_conditions",
           "control_error"]

#: the joints the cross setting draws from (OmniControl's six), SMPL names.
CONTROL_JOINTS = ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist")


def joint_indices(joints: Sequence[str]) -> list[int]:
    """SMPL indices of joint names; an unknown name is a one-line error."""
    out = []
    for j in joints:
        if j not in SMPL_JOINTS:
            raise ValueError(f"unknown control joint {j!r}; SMPL joints are {', '.join(SMPL_JOINTS)}")
        out.append(SMPL_JOINTS.index(j))
    return out


def sample_mask(n_frames: int, rng: np.random.Generator, *, density: float,
                joints: Sequence[str] = ()) -> np.ndarray:
    """(n_frames, 24) bool mask: the given joints (or a random non-empty subset of
    :data:`CONTROL_JOINTS` when ``joints`` is empty) controlled on ``density`` of the frames.

    Each controlled joint gets ``max(1, round(density * n_frames))`` frames drawn without
    replacement, independently per joint. ``density == 0`` gives an all-False mask.
    """
    if not 0.0 <= density <= 1.0:
        raise ValueError(f"control density must be in [0, 1], got {density}")
    if n_frames <= 0:
        raise ValueError(f"n_frames must be positive, got {n_frames}")
    mask = np.zeros((n_frames, len(SMPL_JOINTS)), dtype=bool)
    if density == 0.0:
        return mask
    if joints:
        idx = joint_indices(joints)
    else:
        pool = joint_indices(CONTROL_JOINTS)
        n = int(rng.integers(1, len(pool) + 1))
        idx = sorted(rng.choice(pool, size=n, replace=False).tolist())
    k = max(1, int(round(density * n_frames)))
    for j in idx:
        mask[rng.choice(n_frames, size=k, replace=False), j] = True
    return mask


def sample_training_mask(n_frames: int, rng: np.random.Generator, *, p_none: float = 0.25,
                         min_density: float = 0.01) -> np.ndarray:
    """The cross-training mask: with probability ``p_none`` no control at all (text only);
    otherwise a random joint subset and a density drawn log-uniformly from
    ``[max(min_density, 1 / n_frames), 1]`` (one keyframe up to every frame)."""
    if rng.random() < p_none:
        return np.zeros((n_frames, len(SMPL_JOINTS)), dtype=bool)
    lo = np.log(max(min_density, 1.0 / n_frames))
    density = float(np.exp(rng.uniform(lo, 0.0)))
    return sample_mask(n_frames, rng, density=density)


def make_conditions(motions: Sequence[Motion], *, density: float = 0.25, joints: Sequence[str] = (),
                    max_frames: int = 196, seed: int = 0) -> list[Condition]:
    """Spatial-control conditions from real clips (deterministic per seed).

    For clip i: text = one of its captions (``meta["captions"]``, drawn with the seed; the
    clip name when it has none), n_frames = min(len, max_frames) from its first frame,
    targets = its global joint positions (T, 24, 3), mask per :func:`sample_mask`
    (``joints=()`` = cross setting). ``density == 0`` gives text-only conditions (no
    targets, no mask). The condition id is the clip name (made unique with ``#i``).
    """
    if max_frames <= 0:
        raise ValueError(f"max_frames must be positive, got {max_frames}")
    if not 0.0 <= density <= 1.0:
        raise ValueError(f"control density must be in [0, 1], got {density}")
    if joints:
        joint_indices(joints)
    out, seen = [], set()
    for i, m in enumerate(motions):
        if not isinstance(m, Motion):
            raise MotionError(f"make_conditions needs Motion objects, got {type(m).__name__} at {i}")
        if len(m.skeleton.joint_names) != len(SMPL_JOINTS) or tuple(m.skeleton.joint_names) != SMPL_JOINTS:
            raise MotionError(f"motion {m.name!r}: spatial control needs SMPL-skeleton motions")
        if abs(m.fps - CANONICAL_FPS) > 1e-6:
            m = m.resample(CANONICAL_FPS)
        rng = np.random.default_rng([int(seed), i])
        caps = [str(c) for c in (m.meta.get("captions") or []) if str(c).strip()]
        text = caps[int(rng.integers(len(caps)))] if caps else (m.name or f"motion {i}")
        n = min(m.n_frames, int(max_frames))
        cid = m.name or f"cond{i}"
        if cid in seen:
            cid = f"{cid}#{i}"
        seen.add(cid)
        if density == 0.0:
            out.append(Condition(text=text, n_frames=n, fps=CANONICAL_FPS, id=cid))
            continue
        mask = sample_mask(n, rng, density=density, joints=joints)
        out.append(Condition(text=text, n_frames=n, fps=CANONICAL_FPS, targets=m.positions[:n], mask=mask, id=cid))
    return out


def control_error(motion: Motion, condition: Condition) -> float:
    """Mean distance (m) between the motion's joints and the condition's controlled targets
    (over controlled entries within the motion's length); NaN for a condition without control."""
    if not condition.has_control:
        return float("nan")
    n = min(motion.n_frames, condition.n_frames)
    m = condition.mask[:n]
    if not m.any():
        return float("nan")
    d = np.linalg.norm(motion.positions[:n] - condition.targets[:n], axis=-1)
    return float(d[m].mean())
