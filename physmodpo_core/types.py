"""Value types exchanged between plugins.

All are frozen dataclasses. Arrays are in SI units (metres, seconds, radians),
in the Z-up world frame, and carry their frame rate with them. Quaternions are
``(w, x, y, z)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Mapping

import numpy as np

from .rotations import quat_normalize, quat_slerp
from .skeleton import Skeleton, fk

__all__ = [
    "CANONICAL_FPS",
    "Motion",
    "Condition",
    "TrackResult",
    "RewardScores",
    "PreferencePair",
    "MotionError",
    "check_conditions",
]

#: Frame rate every importer resamples to and every generator produces.
CANONICAL_FPS = 30.0


class MotionError(ValueError):
    """A motion or condition is malformed (NaN values, wrong shapes, zero length...)."""


def _frozen(a: np.ndarray | None, dtype=np.float64) -> np.ndarray | None:
    if a is None:
        return None
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Motion:
    """A kinematic motion on a skeleton.

    Attributes:
        skeleton: the joint tree the rotations refer to.
        fps: frames per second.
        root_pos: (T, 3) root joint position per frame, metres, world Z-up.
        rotations: (T, J, 4) local joint quaternions (w, x, y, z); joint 0 holds the
            root's world orientation.
        name: an identifier (clip name, sample id).
        meta: free-form metadata (content and style labels, caption, source file, ...).
        extras: further per-frame arrays with T rows (e.g. ``"qpos"`` of a robot).

    ``positions`` (T, J, 3) and ``world_rotations`` (T, J, 3, 3) are computed by
    forward kinematics on first access and cached.
    """

    skeleton: Skeleton
    fps: float
    root_pos: np.ndarray
    rotations: np.ndarray
    name: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict)
    extras: Mapping[str, np.ndarray] = field(default_factory=dict)

    units = "m"
    up_axis = "z"

    def __post_init__(self) -> None:
        root_pos = np.asarray(self.root_pos, dtype=np.float64)
        rot = np.asarray(self.rotations, dtype=np.float64)
        label = f"motion {self.name!r}" if self.name else "motion"
        if root_pos.ndim != 2 or root_pos.shape[1] != 3:
            raise MotionError(f"{label}: root_pos must have shape (T, 3), got {root_pos.shape}")
        if rot.shape != (root_pos.shape[0], self.skeleton.n_joints, 4):
            raise MotionError(f"{label}: rotations must have shape (T, {self.skeleton.n_joints}, 4), got {rot.shape}")
        if root_pos.shape[0] == 0:
            raise MotionError(f"{label}: zero-length motion")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise MotionError(f"{label}: frame rate must be positive, got {self.fps}")
        if not np.all(np.isfinite(root_pos)) or not np.all(np.isfinite(rot)):
            raise MotionError(f"{label}: contains NaN or infinite values")
        norms = np.linalg.norm(rot, axis=-1)
        if np.any(norms < 1e-6):
            raise MotionError(f"{label}: contains zero quaternions")
        for k, v in self.extras.items():
            if np.shape(v)[:1] != (root_pos.shape[0],):
                raise MotionError(f"{label}: extra {k!r} has {np.shape(v)[:1]} rows, expected {root_pos.shape[0]}")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "root_pos", _frozen(root_pos))
        object.__setattr__(self, "rotations", _frozen(quat_normalize(rot)))
        object.__setattr__(self, "meta", dict(self.meta))
        object.__setattr__(self, "extras", {k: _frozen(v, np.asarray(v).dtype) for k, v in self.extras.items()})

    # ------------------------------------------------------------------ derived
    @property
    def n_frames(self) -> int:
        return self.root_pos.shape[0]

    @property
    def duration(self) -> float:
        """Seconds covered, counting each frame as 1/fps long."""
        return self.n_frames / self.fps

    @cached_property
    def _fk(self) -> tuple[np.ndarray, np.ndarray]:
        pos, glob = fk(self.skeleton, self.root_pos, self.rotations)
        pos.setflags(write=False)
        glob.setflags(write=False)
        return pos, glob

    @property
    def positions(self) -> np.ndarray:
        """(T, J, 3) global joint positions, metres."""
        return self._fk[0]

    @property
    def world_rotations(self) -> np.ndarray:
        """(T, J, 3, 3) global joint orientations."""
        return self._fk[1]

    # ------------------------------------------------------------------ transforms
    def replace(self, **changes: Any) -> "Motion":
        return replace(self, **changes)

    def translated(self, offset: np.ndarray) -> "Motion":
        """The motion moved by ``offset`` ((3,) or (T, 3), metres); its forward kinematics is this
        motion's moved along (computed once more only if this motion's was never needed)."""
        offset = np.broadcast_to(np.asarray(offset, dtype=np.float64), self.root_pos.shape)
        out = replace(self, root_pos=self.root_pos + offset)
        if "_fk" in self.__dict__:
            pos, glob = self._fk
            pos = pos + offset[:, None, :]
            pos.setflags(write=False)
            out.__dict__["_fk"] = (pos, glob)
        return out

    def slice(self, start: int, stop: int | None = None) -> "Motion":
        sl = slice(start, stop)
        return replace(self, root_pos=self.root_pos[sl], rotations=self.rotations[sl],
                       extras={k: v[sl] for k, v in self.extras.items()})

    def resample(self, fps: float = CANONICAL_FPS) -> "Motion":
        """Resample to ``fps``: linear for positions, slerp for rotations.

        The first frame is kept; the last output frame is the last one that lies
        within the original time span. Extras are linearly interpolated.
        """
        fps = float(fps)
        if fps <= 0:
            raise MotionError(f"target frame rate must be positive, got {fps}")
        if abs(fps - self.fps) < 1e-9:
            return self
        t_src = np.arange(self.n_frames) / self.fps
        n_out = int(np.floor(t_src[-1] * fps + 1e-6)) + 1
        t_out = np.arange(n_out) / fps
        u = np.clip(t_out * self.fps, 0.0, self.n_frames - 1)
        i0 = np.floor(u).astype(int)
        i1 = np.minimum(i0 + 1, self.n_frames - 1)
        w = u - i0
        root = self.root_pos[i0] * (1 - w[:, None]) + self.root_pos[i1] * w[:, None]
        rot = quat_slerp(self.rotations[i0], self.rotations[i1], np.repeat(w[:, None], self.skeleton.n_joints, 1))
        extras = {}
        for k, v in self.extras.items():
            vv = np.asarray(v, dtype=np.float64)
            shape = (-1,) + (1,) * (vv.ndim - 1)
            extras[k] = vv[i0] * (1 - w.reshape(shape)) + vv[i1] * w.reshape(shape)
        return replace(self, fps=fps, root_pos=root, rotations=rot, extras=extras)


@dataclass(frozen=True, eq=False)
class Condition:
    """What a generator is asked for: a text and, optionally, sparse joint targets.

    Attributes:
        text: the caption.
        n_frames: the requested length in frames.
        fps: the frame rate of ``n_frames`` and of the targets.
        targets: optional (T, J, 3) global joint positions, metres (values where
            ``mask`` is False are ignored).
        mask: optional (T, J) bool, True where a target is controlled.
        id: an identifier, stable across rounds (used to pair samples with prompts).
    """

    text: str
    n_frames: int
    fps: float = CANONICAL_FPS
    targets: np.ndarray | None = None
    mask: np.ndarray | None = None
    id: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.text, str):
            raise MotionError("condition text must be a string")
        if int(self.n_frames) <= 0:
            raise MotionError(f"condition {self.id!r}: n_frames must be positive, got {self.n_frames}")
        object.__setattr__(self, "n_frames", int(self.n_frames))
        if (self.targets is None) != (self.mask is None):
            raise MotionError(f"condition {self.id!r}: targets and mask come together")
        if self.targets is not None:
            t = np.asarray(self.targets, dtype=np.float64)
            m = np.asarray(self.mask, dtype=bool)
            if t.ndim != 3 or t.shape[2] != 3 or m.shape != t.shape[:2] or t.shape[0] != self.n_frames:
                raise MotionError(f"condition {self.id!r}: targets (T, J, 3) and mask (T, J) must match "
                                  f"n_frames={self.n_frames}; got {t.shape} and {m.shape}")
            if not np.all(np.isfinite(t[m])):
                raise MotionError(f"condition {self.id!r}: controlled targets contain NaN")
            object.__setattr__(self, "targets", _frozen(np.where(m[..., None], t, 0.0)))
            object.__setattr__(self, "mask", _frozen(m, bool))

    @property
    def has_control(self) -> bool:
        return self.mask is not None and bool(self.mask.any())


@dataclass(frozen=True, eq=False)
class TrackResult:
    """The outcome of tracking a reference motion in simulation.

    Attributes:
        reference: the kinematic motion that was asked for (X).
        motion: the realised motion (X'); as long as the reference when the
            episode succeeded, possibly shorter when it ended early.
        success: True when the episode ran to the end without failure.
        failure_reason: empty on success, else a short reason
            (``"fall"``, ``"nan"``, ``"tracking_error"``, ``"exception: ..."``).
        failure_frame: the frame at which the episode ended, or -1.
        diagnostics: per-frame arrays (``"body_pos_error"`` in metres, contact
            flags, torques ...) with as many rows as ``motion``.
        assist_impulse: total impulse (N s) of any non-physical assist; 0 when
            the body was moved by joint torques alone.
        info: scalar facts (tracker name, simulator, wall time ...).
    """

    reference: Motion
    motion: Motion
    success: bool
    failure_reason: str = ""
    failure_frame: int = -1
    diagnostics: Mapping[str, np.ndarray] = field(default_factory=dict)
    assist_impulse: float = 0.0
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.success and self.failure_reason:
            raise ValueError("a successful track has no failure reason")
        if not self.success and not self.failure_reason:
            raise ValueError("a failed track must give a failure reason")


@dataclass(frozen=True)
class RewardScores:
    """Scores of one candidate, reward name to value; higher is always better."""

    values: Mapping[str, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", {str(k): float(v) for k, v in self.values.items()})

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def names(self) -> tuple[str, ...]:
        return tuple(self.values)


@dataclass(frozen=True, eq=False)
class PreferencePair:
    """A winner and a loser for one condition; both are *kinematic* samples (X, not X').

    Attributes:
        condition: the prompt both were sampled for.
        winner, loser: the kinematic candidates.
        winner_scores, loser_scores: their rewards (computed on the tracked motions).
        gap: the selector's margin between them (fused score difference).
        meta: indices of the candidates among the K samples and selector details.
    """

    condition: Condition
    winner: Motion
    loser: Motion
    winner_scores: RewardScores
    loser_scores: RewardScores
    gap: float = 0.0
    meta: Mapping[str, Any] = field(default_factory=dict)


def check_conditions(conditions, fps: float = CANONICAL_FPS, who: str = "this generator") -> list:
    """``conditions`` as a non-empty list of :class:`Condition` at ``fps``; a one-line ValueError otherwise."""
    conditions = list(conditions)
    if not conditions:
        raise ValueError("no conditions given")
    for i, c in enumerate(conditions):
        if not isinstance(c, Condition):
            raise ValueError(f"conditions[{i}] is a {type(c).__name__}, not a Condition")
        if abs(c.fps - fps) > 1e-6:
            raise ValueError(f"condition {c.id!r} is at {c.fps} fps; {who} works at {fps:g} fps")
    return conditions
