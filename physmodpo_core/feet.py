"""The SMPL foot model, shared by the data pipeline and the SMPL embodiment.

Each foot is two flat-soled boxes: heel and midfoot on the ankle body, toes on the
foot (toe-base) body. In the rest pose both feet's soles lie on one plane,
:data:`ANKLE_SOLE_HEIGHT` below the lower ankle joint. The importers put a clip
on the floor with the same boxes (:func:`lowest_sole`), so a motion that the data
pipeline says touches the floor touches it in simulation too.
"""

from __future__ import annotations

import numpy as np

from .skeleton import Skeleton

__all__ = ["ANKLE_SOLE_HEIGHT", "FOOT_JOINTS", "foot_boxes", "sole_points", "lowest_sole", "rest_sole_heights",
           "convex_hull", "clip_polygon", "clamp_to_polygon"]

#: Height of the (lower) ankle joint above the sole plane in the rest pose, metres.
ANKLE_SOLE_HEIGHT = 0.08
#: Heel length behind the ankle, half width, toe-box length and toe-box top above the toe joint (m).
HEEL_LENGTH = 0.06
HALF_WIDTH = 0.045
TOE_LENGTH = 0.055
TOE_TOP = 0.015
#: The bodies that carry sole boxes.
FOOT_JOINTS = ("left_ankle", "left_foot", "right_ankle", "right_foot")


def _sole_plane(skeleton: Skeleton) -> float:
    rest = skeleton.rest_positions()
    return float(min(rest[skeleton.index("left_ankle"), 2], rest[skeleton.index("right_ankle"), 2])
                 - ANKLE_SOLE_HEIGHT)


def rest_sole_heights(skeleton: Skeleton) -> dict[str, float]:
    """Height of each foot joint (ankles and toe bases) above the sole plane in the rest pose, m."""
    rest = skeleton.rest_positions()
    sole_z = _sole_plane(skeleton)
    return {n: float(rest[skeleton.index(n), 2] - sole_z) for n in FOOT_JOINTS}


def foot_boxes(skeleton: Skeleton) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per foot body: ``(centre (3,), half sizes (3,), yaw)`` of its box in the body's frame.

    The boxes point along the rest ankle-to-toe heading (``yaw`` about z) and their
    bottoms lie on the common sole plane.
    """
    rest = skeleton.rest_positions()
    sole_z = _sole_plane(skeleton)
    out = {}
    for s in ("left", "right"):
        a, f = skeleton.index(f"{s}_ankle"), skeleton.index(f"{s}_foot")
        toe = rest[f] - rest[a]
        yaw = float(np.arctan2(toe[1], toe[0]))
        u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        length = float(np.hypot(toe[0], toe[1]))
        bottom = sole_z - rest[a, 2]
        out[f"{s}_ankle"] = (u * ((length - HEEL_LENGTH) / 2) + np.array([0.0, 0.0, bottom / 2]),
                             np.array([(length + HEEL_LENGTH) / 2, HALF_WIDTH, -bottom / 2]), yaw)
        toe_bottom = sole_z - rest[f, 2]
        out[f"{s}_foot"] = (u * (TOE_LENGTH / 2) + np.array([0.0, 0.0, (TOE_TOP + toe_bottom) / 2]),
                            np.array([TOE_LENGTH / 2, HALF_WIDTH, (TOE_TOP - toe_bottom) / 2]), yaw)
    return out


def sole_points(skeleton: Skeleton) -> dict[str, np.ndarray]:
    """Per foot body: the four bottom corners (4, 3) of its box, in the body's frame."""
    out = {}
    for name, (centre, half, yaw) in foot_boxes(skeleton).items():
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out[name] = np.array([centre + rot @ np.array([sx * half[0], sy * half[1], -half[2]])
                              for sx in (-1, 1) for sy in (-1, 1)])
    return out


def lowest_sole(skeleton: Skeleton, positions: np.ndarray, world_rotations: np.ndarray) -> np.ndarray:
    """(T,) height of the lowest sole corner per frame, from joint positions and world rotations."""
    pts = []
    for name, corners in sole_points(skeleton).items():
        j = skeleton.index(name)
        pts.append(positions[:, j, None, :] + np.einsum("tij,pj->tpi", world_rotations[:, j], corners))
    return np.concatenate(pts, axis=1)[..., 2].min(axis=1)


# ---------------------------------------------------------------------------- support polygons


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def convex_hull(points: np.ndarray) -> np.ndarray:
    """(H, 2) counter-clockwise convex hull of (N, 2) points (monotone chain; collinear points dropped)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        return pts.copy()
    P = sorted(map(tuple, pts.tolist()))  # by x, then y (on Python floats: a few dozen points per call)
    lower: list = []
    upper: list = []
    for q in P:
        while len(lower) >= 2 and _cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    for q in reversed(P):
        while len(upper) >= 2 and _cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64).reshape(-1, pts.shape[1])


def clip_polygon(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of a convex polygon (H, 2) where ``normal . p <= offset`` (may be empty: (0, 2))."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        da, db = float(normal @ a) - offset, float(normal @ b) - offset
        if da <= 0:
            out.append(a)
        if (da < 0 < db) or (db < 0 < da):
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out).reshape(-1, 2)


def clamp_to_polygon(p: np.ndarray, pts: np.ndarray, margin: float) -> np.ndarray:
    """The point of the convex hull of ``pts`` (shrunk by ``margin`` towards its centroid) nearest ``p``.

    The hull's vertices move ``margin`` towards the centroid but never closer than a quarter of
    their distance, so a small support keeps a region; one point or a segment clamps onto it.
    """
    p = np.asarray(p, dtype=np.float64)
    pts = np.asarray(pts, dtype=np.float64)
    if len(pts) == 1:
        return pts[0].copy()
    centre = pts.mean(axis=0)
    hull = convex_hull(pts)
    span = np.linalg.norm(hull - centre, axis=1, keepdims=True)
    hull = centre + (hull - centre) * np.maximum(span - margin, 0.25 * span) / np.maximum(span, 1e-9)
    if len(hull) < 3:
        a, b = hull[0], hull[-1]
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        return a + t * ab
    corners = hull.tolist()
    q = (float(p[0]), float(p[1]))
    if all(_cross(corners[i - 1], corners[i], q) >= 0 for i in range(len(corners))):
        return p.copy()
    best, best_d = p, np.inf
    for i in range(len(hull)):
        a, b = hull[i], hull[(i + 1) % len(hull)]
        ab = b - a
        q = a + np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0) * ab
        d = float(np.linalg.norm(p - q))
        if d < best_d:
            best, best_d = q, d
    return best
