"""``track``: the tracking-distortion reward R_track = -||X' - X||^2 (paper eq. 5).

Normalisation: the squared distance of each joint's global position, averaged over
frames and joints (m^2), so that the score does not grow with the clip length or
the joint count. The paper writes the plain squared norm; the mean only rescales it
per clip length, which matters for comparing clips of different lengths.
"""

from __future__ import annotations

import numpy as np

from . import RewardBase, TrackParams

__all__ = ["TrackReward", "tracking_distortion"]


def tracking_distortion(tracked: np.ndarray, reference: np.ndarray) -> float:
    """Mean over frames and joints of the squared distance between two (T, J, 3) position arrays, m^2."""
    a, b = np.asarray(tracked, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"tracked and reference positions must both be (T, J, 3); got {a.shape} and {b.shape}")
    return float(np.mean(np.sum((a - b) ** 2, axis=-1)))


class TrackReward(RewardBase):
    """-mean_{t,j} ||p'_tj - p_tj||^2 (m^2); 0 for a perfect track."""

    name = "track"

    def __init__(self, params: TrackParams | None = None) -> None:
        super().__init__(params or TrackParams())

    def _score_successful(self, results, conditions) -> np.ndarray:
        out = []
        for r in results:
            if r.motion.skeleton.n_joints != r.reference.skeleton.n_joints:
                raise ValueError(f"reward track: tracked motion has {r.motion.skeleton.n_joints} joints, "
                                 f"its reference {r.reference.skeleton.n_joints}")
            out.append(0.0 - tracking_distortion(r.motion.positions, r.reference.positions))
        return np.asarray(out)
