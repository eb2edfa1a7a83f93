"""The built-in pair selectors: ``dominance`` (the paper's rule) and ``fuse`` (its ablation baseline).

Both see the K candidates of one condition with their reward scores (computed on the
tracked motions) and track outcomes. A failed candidate never wins (it may lose).

Fused score, shared by both: each reward is normalised *per condition over its K
candidates* (``normalize``: ``"minmax"`` maps the worst candidate to 0 and the best to 1,
``"zscore"`` subtracts the mean and divides by the standard deviation, ``"none"`` keeps
raw values), so that rewards of different scales (m^2, shares, cosines) weigh alike;
a reward with the same value on every candidate becomes 0. Failed candidates enter
the normalisation with the ``worst`` value the rewards gave them, so a fall is the
lowest candidate on every reward. The fused score is the weighted mean
``sum_m w_m n_m / sum_m w_m`` (weights default to 1), in [0, 1] with ``"minmax"``; the
``threshold`` on the winner-loser gap is in these units.

Rewards listed in ``control_rewards`` take part only when the condition has spatial
control (the paper's S(C) adds R_control only then).

Discovery imports only this module; the selector modules are imported when built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Mapping, Sequence

import numpy as np

from physmodpo_core import hookimpl

__all__ = ["DominanceParams", "FuseParams", "score_matrix", "active_rewards", "fused_scores"]

Normalize = Literal["minmax", "zscore", "none"]


def _check_weights(weights: Mapping[str, float]) -> None:
    for k, w in weights.items():
        if not np.isfinite(w) or w < 0:
            raise ValueError(f"weight of {k!r} must be finite and >= 0, got {w}")


@dataclass(frozen=True)
class DominanceParams:
    """Params of ``dominance``.

    A candidate pair (w, l) is valid when w's track succeeded and
    ``R_m(w) - R_m(l) > margin_m`` for every active reward m (raw reward units); among
    the valid pairs the one with the largest fused-score gap is kept if that gap
    exceeds ``threshold``.
    """

    #: per-reward margin in that reward's units (e.g. {track: 0.001}); a very negative
    #: margin (e.g. -1e9) switches the reward off in the gate
    margins: dict[str, float] = field(default_factory=dict)
    default_margin: float = 0.0  #: margin of rewards not in ``margins``; 0 is the paper's strict dominance (eq. 9)
    weights: dict[str, float] = field(default_factory=dict)  #: fused-score weights; rewards not listed weigh 1
    threshold: float = 0.0  #: the chosen pair's fused gap must exceed this (fused-score units)
    normalize: Normalize = "minmax"  #: per-condition normalisation of each reward over the K candidates
    #: leave out of the gate a reward equal on every successful candidate (it orders nothing; without
    #: this a reward that is 0 for all, e.g. slide when no foot slides, would forbid every pair)
    skip_constant: bool = True
    control_rewards: tuple[str, ...] = ("control",)  #: rewards used only for conditions with spatial control

    def __post_init__(self):
        _check_weights(self.weights)
        if not all(np.isfinite(v) for v in self.margins.values()) or not np.isfinite(self.default_margin):
            raise ValueError("margins must be finite (use a very negative one such as -1e9 to switch a reward off)")
        if not np.isfinite(self.threshold):
            raise ValueError("threshold must be finite")


@dataclass(frozen=True)
class FuseParams:
    """Params of ``fuse``: the best fused score wins over the worst (paper supplement, "Fuse score")."""

    weights: dict[str, float] = field(default_factory=dict)  #: rewards not listed weigh 1
    threshold: float = 0.0  #: the fused gap must exceed this
    normalize: Normalize = "minmax"
    control_rewards: tuple[str, ...] = ("control",)

    def __post_init__(self):
        _check_weights(self.weights)
        if not np.isfinite(self.threshold):
            raise ValueError("threshold must be finite")


def score_matrix(candidates: Sequence, scores: Sequence, success: Sequence[bool],
                 selector: str) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """``(reward names, (K, M) scores, (K,) success)``, checking that the inputs agree."""
    k = len(candidates)
    if len(scores) != k or len(success) != k:
        raise ValueError(f"selector {selector}: {k} candidates, {len(scores)} score sets and "
                         f"{len(success)} success flags; they must match")
    if k == 0:
        return (), np.zeros((0, 0)), np.zeros(0, bool)
    names = tuple(scores[0].names())
    for i, s in enumerate(scores):
        if set(s.names()) != set(names):
            raise ValueError(f"selector {selector}: candidate {i} has rewards {sorted(s.names())}, "
                             f"candidate 0 {sorted(names)}")
    r = np.array([[s[n] for n in names] for s in scores], dtype=np.float64).reshape(k, len(names))
    if not np.all(np.isfinite(r)):
        raise ValueError(f"selector {selector}: reward scores must be finite")
    return names, r, np.asarray([bool(x) for x in success])


def active_rewards(names: Sequence[str], condition, control_rewards: Sequence[str]) -> list[int]:
    """Columns that count for this condition (control rewards only with spatial control)."""
    return [j for j, n in enumerate(names) if n not in control_rewards or condition.has_control]


def _unknown(keys, names, what: str, selector: str) -> None:
    bad = sorted(set(keys) - set(names))
    if bad:
        raise ValueError(f"selector {selector}: {what} name rewards {bad} that the candidates were not scored "
                         f"with (scored: {list(names)})")


def fused_scores(r: np.ndarray, names: Sequence[str], cols: Sequence[int], weights: Mapping[str, float],
                 normalize: str) -> np.ndarray:
    """Weighted mean over ``cols`` of each reward normalised over the K candidates; (K,)."""
    if not len(cols):
        return np.zeros(r.shape[0])
    x = r[:, list(cols)]
    if normalize == "minmax":
        lo, span = x.min(axis=0), np.ptp(x, axis=0)
        n = np.where(span > 0, (x - lo) / np.where(span > 0, span, 1.0), 0.0)
    elif normalize == "zscore":
        sd = x.std(axis=0)
        n = np.where(sd > 0, (x - x.mean(axis=0)) / np.where(sd > 0, sd, 1.0), 0.0)
    elif normalize == "none":
        n = x
    else:
        raise ValueError(f"unknown normalisation {normalize!r}; use minmax, zscore or none")
    w = np.array([float(weights.get(names[j], 1.0)) for j in cols])
    if w.sum() <= 0:
        raise ValueError("the fused-score weights of the active rewards sum to 0")
    return n @ w / w.sum()


@hookimpl
def physmodpo_register_selectors(register):
    register("dominance", factory="physmodpo_plugins.selectors.dominance:DominanceSelector", params=DominanceParams,
             summary="pairs where the winner beats the loser on every reward by a margin; largest fused gap")
    register("fuse", factory="physmodpo_plugins.selectors.fuse:FuseSelector", params=FuseParams,
             summary="normalised weighted sum of rewards, best vs worst (the paper's weaker ablation)")
