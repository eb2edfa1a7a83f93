"""``slide``: the foot-sliding reward R_slide (paper eq. 6).

R_slide(X') = -(1/N) sum_i 1[h_feet(X', i) < h0] 1[v_xy_feet(X', i) > v0], with
N = T - 1 frame pairs of the tracked motion. Frame pair i slides when some foot
joint is below h0 in both frames i and i+1 and its horizontal speed
||p_{i+1} - p_i||_xy * fps exceeds v0 (OR over the feet, like the skating metric of
REFERENCE "Metrics", without its 5-frame moving average: the reward counts every
slipping frame). Heights are z of the foot joints (the embedded data put the floor
at z = 0). A one-frame motion has no frame pair and scores 0.
"""

from __future__ import annotations

import numpy as np

from . import RewardBase, SlideParams

__all__ = ["SlideReward", "sliding_share", "foot_indices"]


def foot_indices(skeleton, names) -> list[int]:
    """Indices of the named foot joints, or of the joints named ``*ankle*`` when none of them exists."""
    idx = [skeleton.index(n) for n in names if n in skeleton.joint_names]
    if not idx:
        idx = [i for i, n in enumerate(skeleton.joint_names) if "ankle" in n][:2]
    if not idx:
        raise ValueError(f"skeleton {skeleton.name!r} has none of the foot joints {list(names)} and no ankle joint")
    return idx


def sliding_share(positions: np.ndarray, fps: float, feet: list[int], h0: float, v0: float) -> float:
    """Share of frame pairs of positions (T, J, 3) in which a foot is low (both frames) and slides."""
    p = np.asarray(positions, dtype=np.float64)[:, feet]
    if p.shape[0] < 2:
        return 0.0
    low = (p[:-1, :, 2] < h0) & (p[1:, :, 2] < h0)
    speed = np.linalg.norm(np.diff(p[..., :2], axis=0), axis=-1) * fps
    return float(np.mean(np.any(low & (speed > v0), axis=1)))


class SlideReward(RewardBase):
    """Minus the share of frame pairs with a sliding foot; in [-1, 0], 0 when no foot slides."""

    name = "slide"

    def __init__(self, params: SlideParams | None = None) -> None:
        super().__init__(params or SlideParams())

    def _score_successful(self, results, conditions) -> np.ndarray:
        p = self.params
        return np.asarray([0.0 - sliding_share(r.motion.positions, r.motion.fps,
                                               foot_indices(r.motion.skeleton, p.feet), p.h0, p.v0)
                           for r in results])
