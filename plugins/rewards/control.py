"""``control``: the spatial-control reward R_control (paper eq. 8).

R_control(X', C_s) = -||W * (X' - C_s)||^2 / ||W||_1 with W the (T, J) mask of the
controlled (frame, joint) entries: the squared distance (m^2) of each controlled
joint's global position to its target, summed and divided by the number of
controlled entries. A condition without control scores 0 (the reward then carries no
preference; the paper leaves it out of S(C) for text-only prompts).
"""

from __future__ import annotations

import numpy as np

from . import ControlParams, RewardBase

__all__ = ["ControlReward", "masked_squared_error"]


def masked_squared_error(positions: np.ndarray, targets: np.ndarray, mask: np.ndarray) -> float:
    """sum_{mask} ||p - target||^2 / |mask| for positions and targets (T, J, 3), mask (T, J); 0 for an empty mask."""
    p, t, m = np.asarray(positions, np.float64), np.asarray(targets, np.float64), np.asarray(mask, bool)
    if p.shape != t.shape or m.shape != p.shape[:2]:
        raise ValueError(f"positions {p.shape}, targets {t.shape} and mask {m.shape} do not match")
    n = int(m.sum())
    if n == 0:
        return 0.0
    d2 = np.sum((p - t) ** 2, axis=-1)
    return float(d2[m].sum() / n)


class ControlReward(RewardBase):
    """-masked mean squared distance to the spatial targets (m^2); 0 without control."""

    name = "control"

    def __init__(self, params: ControlParams | None = None) -> None:
        super().__init__(params or ControlParams())

    def _score_successful(self, results, conditions) -> np.ndarray:
        out = []
        for r, c in zip(results, conditions):
            if not c.has_control:
                out.append(0.0)
                continue
            pos = r.motion.positions
            if pos.shape[:2] != c.mask.shape:
                raise ValueError(f"reward control: condition {c.id!r} has targets for {c.mask.shape} "
                                 f"(frames, joints), the tracked motion has {pos.shape[:2]}")
            out.append(0.0 - masked_squared_error(pos, c.targets, c.mask))
        return np.asarray(out)
