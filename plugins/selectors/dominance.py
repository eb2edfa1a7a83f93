"""``dominance``: the paper's pair rule (eq. 9) as the public code applies it.

1. Gate: (w, l) is a valid pair iff w's track succeeded, w != l, and
   ``R_m(w) - R_m(l) > margin_m`` for every active reward m. Active: every reward, less
   control rewards on a prompt without control, and (``skip_constant``) less a reward
   equal on every successful candidate (e.g. slide when no successful track slides;
   failed candidates hold the reward's ``worst`` and lose on it anyway; with a single
   successful candidate, equal on every candidate).
2. Among valid pairs keep the largest gap of the fused score (see the package
   docstring for the normalisation); ties go to the smallest (w, l) in candidate order.
3. Keep it only if that gap exceeds ``threshold``; otherwise (or with no valid pair)
   the condition gives no pair.
"""

from __future__ import annotations

import numpy as np

from physmodpo_core.types import PreferencePair

from . import DominanceParams, _unknown, active_rewards, fused_scores, score_matrix

__all__ = ["DominanceSelector"]


class DominanceSelector:
    name = "dominance"

    def __init__(self, params: DominanceParams | None = None) -> None:
        self.params = params or DominanceParams()

    def select(self, condition, candidates, scores, success):
        p = self.params
        names, r, ok = score_matrix(candidates, scores, success, self.name)
        if len(candidates) < 2 or not ok.any():
            return None
        _unknown(p.margins, names, "margins", self.name)
        _unknown(p.weights, names, "weights", self.name)
        cols = active_rewards(names, condition, p.control_rewards)
        if p.skip_constant:  # constant over the successful candidates (failures hold `worst` and lose anyway)
            pool = ok if ok.sum() >= 2 else np.ones_like(ok)
            cols = [j for j in cols if np.ptp(r[pool, j]) > 0]
        if not cols:
            return None
        margin = np.array([float(p.margins.get(names[j], p.default_margin)) for j in cols])
        diff = r[:, None, cols] - r[None, :, cols]  # (K, K, M): R(w) - R(l)
        valid = np.all(diff > margin, axis=-1) & ok[:, None]
        np.fill_diagonal(valid, False)
        n_valid = int(valid.sum())
        if n_valid == 0:
            return None
        fused = fused_scores(r, names, cols, p.weights, p.normalize)
        gap = np.where(valid, fused[:, None] - fused[None, :], -np.inf)
        w, lo = np.unravel_index(int(np.argmax(gap)), gap.shape)
        best = float(gap[w, lo])
        if not best > p.threshold:
            return None
        return PreferencePair(
            condition=condition, winner=candidates[w], loser=candidates[lo],
            winner_scores=scores[w], loser_scores=scores[lo], gap=best,
            meta={"selector": self.name, "winner": int(w), "loser": int(lo), "n_valid": n_valid,
                  "rewards": [names[j] for j in cols], "fused": [float(f) for f in fused],
                  "normalize": p.normalize, "winner_success": True, "loser_success": bool(ok[lo])})
