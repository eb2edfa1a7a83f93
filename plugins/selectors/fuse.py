"""``fuse``: the score-fusion baseline of the paper's supplement ("Fuse score").

Each reward is normalised per condition over the K candidates, the weighted mean is
the fused score; the best successful candidate wins over the lowest-scoring other
candidate, if the gap exceeds ``threshold``. The paper found it worse than dominance
and sensitive to the weights (Err 0.1476 vs 0.1421, FID 1.61 vs 1.17).
"""

from __future__ import annotations

import numpy as np

from physmodpo_core.types import PreferencePair

from . import FuseParams, _unknown, active_rewards, fused_scores, score_matrix

__all__ = ["FuseSelector"]


class FuseSelector:
    name = "fuse"

    def __init__(self, params: FuseParams | None = None) -> None:
        self.params = params or FuseParams()

    def select(self, condition, candidates, scores, success):
        p = self.params
        names, r, ok = score_matrix(candidates, scores, success, self.name)
        if len(candidates) < 2 or not ok.any():
            return None
        _unknown(p.weights, names, "weights", self.name)
        cols = active_rewards(names, condition, p.control_rewards)
        fused = fused_scores(r, names, cols, p.weights, p.normalize)
        w = int(np.argmax(np.where(ok, fused, -np.inf)))  # first best among the successful
        others = fused.copy()
        others[w] = np.inf
        lo = int(np.argmin(others))
        gap = float(fused[w] - fused[lo])
        if not gap > p.threshold:
            return None
        return PreferencePair(
            condition=condition, winner=candidates[w], loser=candidates[lo],
            winner_scores=scores[w], loser_scores=scores[lo], gap=gap,
            meta={"selector": self.name, "winner": w, "loser": lo, "rewards": [names[j] for j in cols],
                  "fused": [float(f) for f in fused], "normalize": p.normalize,
                  "winner_success": True, "loser_success": bool(ok[lo])})
