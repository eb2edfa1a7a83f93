"""Motion quality metrics, computed as REFERENCE.md defines them (on tracked motions X').

* :func:`jerk` — third finite difference of joint positions times fps^3, L2 over xyz,
  mean over joints and frames (m/s^3).
* :func:`foot_skating_ratio` — share of frame pairs in which a foot is in contact (below
  0.05 m in both frames) and slides horizontally faster than 0.5 m/s, its 5-frame moving
  average too; OR over the feet; divided by the real (unpadded) number of frame pairs.
"""

from __future__ import annotations

import numpy as np

__all__ = ["jerk", "foot_skating_ratio", "FOOT_HEIGHT", "FOOT_SPEED"]

#: contact height and sliding speed thresholds of the skating ratio
FOOT_HEIGHT = 0.05
FOOT_SPEED = 0.5


def jerk(positions: np.ndarray, fps: float) -> float:
    """Mean jerk magnitude (m/s^3) of joint positions (T, J, 3); 0 for fewer than 4 frames."""
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] < 4:
        return 0.0
    d3 = np.diff(p, n=3, axis=0) * fps ** 3
    return float(np.linalg.norm(d3, axis=-1).mean())


def _moving_average(x: np.ndarray, n: int = 5) -> np.ndarray:
    if len(x) < n:
        return x
    k = np.ones(n) / n
    pad = np.concatenate([np.repeat(x[:1], n // 2), x, np.repeat(x[-1:], n - 1 - n // 2)])
    return np.convolve(pad, k, mode="valid")


def foot_skating_ratio(positions: np.ndarray, fps: float, feet: list[int], height: float = FOOT_HEIGHT,
                       speed: float = FOOT_SPEED) -> float:
    """Share of frame pairs with a skating foot (see the module docstring)."""
    p = np.asarray(positions, dtype=np.float64)
    if p.shape[0] < 2:
        return 0.0
    skate = np.zeros(p.shape[0] - 1, dtype=bool)
    for j in feet:
        z = p[:, j, 2]
        contact = (z[:-1] < height) & (z[1:] < height)
        v = np.linalg.norm(np.diff(p[:, j, :2], axis=0), axis=-1) * fps
        skate |= contact & (v > speed) & (_moving_average(v) > speed)
    return float(skate.mean())
