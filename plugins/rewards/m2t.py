"""``m2t``: the text-adherence reward R_M2T = cos(TMR_text(C_t), TMR_motion(X')) (paper eq. 7).

Uses the *reward* evaluator of :mod:`physmodpo_core.evaluator` (``load_evaluator("reward")``),
never the judge that the reported metrics use (REFERENCE: never the same model for the
reward and for the metrics). The evaluator is loaded on the first call of :meth:`score`,
so building the plugin is cheap. Its encoders return unit vectors, so the cosine is
the dot product (renormalised here all the same).
"""

from __future__ import annotations

import numpy as np

from . import M2TParams, RewardBase

__all__ = ["M2TReward"]


def _unit(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


class M2TReward(RewardBase):
    """cos(text embedding, tracked-motion embedding) in [-1, 1]."""

    name = "m2t"

    def __init__(self, params: M2TParams | None = None, evaluator=None) -> None:
        super().__init__(params or M2TParams())
        self._evaluator = evaluator

    @property
    def evaluator(self):
        if self._evaluator is None:
            from physmodpo_core.evaluator import load_evaluator

            self._evaluator = load_evaluator("reward", self.params.checkpoint or None)
        return self._evaluator

    def _score_successful(self, results, conditions) -> np.ndarray:
        ev, bs = self.evaluator, self.params.batch_size
        motions = [r.motion for r in results]
        m = np.concatenate([np.asarray(ev.encode_motions(motions[i:i + bs])) for i in range(0, len(motions), bs)])
        t = np.asarray(ev.encode_texts([c.text for c in conditions]))
        if m.shape != t.shape or m.shape[0] != len(results):
            raise ValueError(f"reward m2t: evaluator gave motion embeddings {m.shape} and text embeddings {t.shape}")
        return np.clip(np.sum(_unit(m) * _unit(t), axis=-1), -1.0, 1.0)
