"""The built-in rewards of the paper (section 3.3): track, slide, m2t, control.

Every reward scores the *tracked* motion ``result.motion`` (X'), higher is better.
A failed track (``result.success`` False) gets exactly :attr:`worst`; every
successful one is clipped to ``>= worst`` so that selectors can compare them.
Successful results have X' as long as X; a shorter X' only ever arrives through
the failure path.

Discovery imports only this module (params dataclasses and the hook); each
reward's implementation module is imported when the reward is built.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from physmodpo_core import hookimpl

__all__ = ["TrackParams", "SlideParams", "M2TParams", "ControlParams", "RewardBase"]


@dataclass(frozen=True)
class TrackParams:
    """Params of ``track``: -mean_{t,j} ||p'_tj - p_tj||^2 over global joint positions (m^2)."""

    worst: float = -1.0  #: score of a failed track; successful scores are clipped to it (1 m RMS error)

    def __post_init__(self):
        if not np.isfinite(self.worst) or self.worst > 0:
            raise ValueError("worst must be finite and <= 0")


@dataclass(frozen=True)
class SlideParams:
    """Params of ``slide``: minus the share of frame pairs in which a low foot moves fast horizontally."""

    h0: float = 0.05  #: contact height of the foot joint, m (paper, after OmniControl)
    v0: float = 0.5  #: sliding speed, m/s (paper)
    #: foot joints: the SMPL toe bases, 3 cm above the sole at rest (the ankles sit 8 cm above it,
    #: so they are never under h0); a skeleton without them falls back to its joints named "*ankle*"
    feet: tuple[str, ...] = ("left_foot", "right_foot")
    worst: float = -1.0  #: score of a failed track (the lowest possible: sliding in every frame)

    def __post_init__(self):
        if self.h0 <= 0 or self.v0 <= 0:
            raise ValueError("h0 and v0 must be positive")
        if not self.feet:
            raise ValueError("feet must name at least one joint")
        if not np.isfinite(self.worst) or self.worst > -1.0:
            raise ValueError("worst must be finite and <= -1 (a successful slide score lies in [-1, 0])")


@dataclass(frozen=True)
class M2TParams:
    """Params of ``m2t``: cos(text, motion) in the reward evaluator's latent space."""

    #: a reward-role evaluator checkpoint (.safetensors); "" = the shipped data/models/evaluator-reward.
    #: The role is fixed to "reward": the judge behind the reported metrics is refused (never the same model).
    checkpoint: str = ""
    batch_size: int = 64  #: motions encoded per call
    worst: float = -1.0  #: score of a failed track (the lowest cosine)

    def __post_init__(self):
        if self.batch_size < 1:
            raise ValueError("batch_size must be >= 1")
        if not np.isfinite(self.worst) or self.worst > -1.0:
            raise ValueError("worst must be finite and <= -1")


@dataclass(frozen=True)
class ControlParams:
    """Params of ``control``: -sum W ||p' - target||^2 / ||W||_1 over the controlled (frame, joint) entries."""

    worst: float = -1.0  #: score of a failed track; successful scores are clipped to it (1 m RMS error)

    def __post_init__(self):
        if not np.isfinite(self.worst) or self.worst > 0:
            raise ValueError("worst must be finite and <= 0")


class RewardBase:
    """Template: checks the batch, gives failures ``worst``, clips the rest to ``>= worst``."""

    name = ""

    def __init__(self, params) -> None:
        self.params = params
        self.worst = float(params.worst)

    def _score_successful(self, results: Sequence, conditions: Sequence) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def score(self, results: Sequence, conditions: Sequence) -> np.ndarray:
        results, conditions = list(results), list(conditions)
        if len(results) != len(conditions):
            raise ValueError(f"reward {self.name}: {len(results)} results but {len(conditions)} conditions")
        out = np.full(len(results), self.worst, dtype=np.float64)
        ok = [i for i, r in enumerate(results) if r.success]
        for i in ok:
            r = results[i]
            if r.motion.n_frames != r.reference.n_frames:
                raise ValueError(f"reward {self.name}: successful track {i} has {r.motion.n_frames} frames, "
                                 f"its reference {r.reference.n_frames}; a shorter X' must be a failed result")
        if ok:
            s = np.asarray(self._score_successful([results[i] for i in ok], [conditions[i] for i in ok]),
                           dtype=np.float64)
            if s.shape != (len(ok),) or not np.all(np.isfinite(s)):
                raise ValueError(f"reward {self.name}: non-finite or misshaped scores {s}")
            out[ok] = np.maximum(s, self.worst)
        return out


@hookimpl
def physmodpo_register_rewards(register):
    register("track", factory="physmodpo_plugins.rewards.track:TrackReward", params=TrackParams,
             summary="-mean squared distance (m^2) between tracked and reference joint positions")
    register("slide", factory="physmodpo_plugins.rewards.slide:SlideReward", params=SlideParams,
             summary="-share of frames whose low foot slides (h < h0 = 0.05 m, v_xy > v0 = 0.5 m/s)")
    register("m2t", factory="physmodpo_plugins.rewards.m2t:M2TReward", params=M2TParams,
             summary="cosine of text and tracked motion in the reward text-motion evaluator")
    register("control", factory="physmodpo_plugins.rewards.control:ControlReward", params=ControlParams,
             summary="-masked mean squared distance (m^2) of tracked joints to the spatial targets (0 without)")
