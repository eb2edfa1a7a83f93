"""Keeping a centre-of-mass path's zero-moment point over its feet (the cart-table model).

A kinematic clip's centre of mass says nothing of whether its feet can carry it: a human's
forward lean on a robot's short feet, a capture's narrow walk on wide hips, or simply capture
noise put the path's zero-moment point (ZMP) outside the support on many frames, and no
torque-only body can follow such frames. :func:`supported_shift` computes the horizontal shift
of the whole path, over the whole clip at once, that brings the point back onto the support
where it left it. The retargeting moves the robots' centre-of-mass targets by it
(:mod:`physmodpo_plugins.embodiments.retarget_ik`), and the whole-body trackers move their
root and centre-of-mass targets by it (``support_shift``).

The point-mass (cart-table) model: a path ``c`` with acceleration ``c''`` has its ZMP at
``c - lever c''`` horizontally, ``lever = z / (g + z'')``. A shift ``d`` then moves the point by
``d - lever d''``; so the path moves ahead of time and accelerates the other way where the point
must go towards a foot, as a walking body does. (Shifting the path frame by frame by the point's
miss instead, smoothed over 0.1 s, moved the point further out by its own acceleration: on the
H1's lateral sway up to 65 cm outside its feet, where the human's was 20 cm off them.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["ZMP_SMOOTH_FRAMES", "ZMP_EDGE_FRAMES", "CART_SMOOTH", "FLIGHT_GUARD_S", "smoothed_path",
           "point_and_lever", "zero_moment_point", "cart_table_shift", "near_flight", "supported_shift"]

#: the path is smoothed over this many frames (std) before its zero-moment point is taken
ZMP_SMOOTH_FRAMES = 2.0
#: the point is not held to the support on this many frames at either end of a clip, where it
#: depends on the path's made-up extension (in a test, a path accelerating at its ends had it 16 to
#: 39 cm out there; holding those frames leaked a 6.4 cm shift into the middle of the clip)
ZMP_EDGE_FRAMES = 3
#: weight of the shift's acceleration (as the point's move it causes) against the point's misses
CART_SMOOTH = 1e-2
#: ... and the point is kept where it is within this of a flight phase (no foot on the floor), s: a
#: run's point-mass zero-moment point swings far outside short feet every stride, and following it
#: moved the H1's running target back and forth by up to 17 cm, accelerating it in flight (not
#: ballistic); leaving those frames free instead let the shift run on through the runs
FLIGHT_GUARD_S = 0.3

GRAVITY = 9.81


def smoothed_path(com: np.ndarray, fps: float, sigma: float = ZMP_SMOOTH_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """(path, acceleration), both (T, 3): ``com`` smoothed (``sigma`` frames) and its second derivative.

    The path is extended at both ends at its end velocities before smoothing, so a clip cut in
    mid-stride gets no made-up braking at its ends.
    """
    from .tracking import gaussian_smooth

    r = int(np.ceil(3 * sigma)) + 2
    steps = np.arange(1, r + 1)[:, None]
    ext = np.concatenate([com[0] - (com[1] - com[0]) * steps[::-1], com, com[-1] + (com[-1] - com[-2]) * steps])
    c = gaussian_smooth(ext, sigma)
    acc = (np.gradient(np.gradient(c, axis=0), axis=0) * fps ** 2)[r:-r]
    return c[r:-r], acc


def point_and_lever(c: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(zero-moment point (T, 2), lever (T,)) of a point-mass path ``c`` with acceleration ``acc``: the
    lever is ``z / (g + z'')`` and the point ``c - lever * c''`` (horizontally)."""
    lever = c[:, 2] / np.maximum(GRAVITY + acc[:, 2], 1.0)
    return c[:, :2] - lever[:, None] * acc[:, :2], lever


def zero_moment_point(com: np.ndarray, fps: float, sigma: float = ZMP_SMOOTH_FRAMES) -> np.ndarray:
    """(T, 2) zero-moment point of a point mass on the path ``com`` (T, 3), on the path smoothed by
    :func:`smoothed_path`."""
    if len(com) < 3:
        return com[:, :2].copy()
    return point_and_lever(*smoothed_path(com, fps, sigma))[0]


def cart_table_shift(lever: np.ndarray, zmp_shift: np.ndarray, weight: np.ndarray, fps: float) -> np.ndarray:
    """(T, 2) horizontal shift ``d`` of a point-mass path that moves its zero-moment point by
    ``zmp_shift`` (T, 2) on the frames with ``weight`` (T,) 1, in the least-squares sense.

    ``d`` moves the point by ``d - lever * d''`` (``lever`` (T,) the path's, :func:`point_and_lever`;
    ``d''`` by central differences). Frames with weight 0 do not constrain the point; there the
    shift goes on with as little acceleration as the others allow (:data:`CART_SMOOTH`). One sparse
    banded solve over the whole clip, both axes.
    """
    from scipy.sparse import diags, identity
    from scipy.sparse.linalg import spsolve

    T = len(lever)
    if T < 3 or not np.any(weight):
        return np.zeros((T, 2))
    rows = np.ones(T)
    rows[[0, -1]] = 0.0  # no second difference on the first and last frames
    d2 = diags([rows[1:] * fps ** 2, -2 * rows * fps ** 2, rows[:-1] * fps ** 2], [-1, 0, 1], shape=(T, T))
    kd2 = diags(lever) @ d2  # the point's move from the shift's acceleration
    a = identity(T) - kd2
    h = a.T @ diags(weight) @ a + CART_SMOOTH * (kd2.T @ kd2) + 1e-9 * identity(T)
    out = spsolve(h.tocsc(), a.T @ (weight[:, None] * zmp_shift))
    return np.asarray(out).reshape(T, 2)


def near_flight(on_floor: np.ndarray, fps: float, guard_s: float = FLIGHT_GUARD_S) -> np.ndarray:
    """(T,) frames within ``guard_s`` of a frame where no foot is on the floor (``on_floor`` (T, F))."""
    flight = ~np.asarray(on_floor, bool).any(axis=1)
    guard = int(round(guard_s * fps))
    if not flight.any() or guard <= 0:
        return flight
    return np.convolve(flight.astype(float), np.ones(2 * guard + 1), mode="same") > 0


def supported_shift(com: np.ndarray, fps: float, on_floor: np.ndarray,
                    support: Callable[[int], np.ndarray | None], margin: float,
                    clamp: Callable[[np.ndarray, np.ndarray, float], np.ndarray] | None = None) -> np.ndarray:
    """(T, 2) horizontal shift of the path ``com`` (T, 3) that keeps its zero-moment point on its support.

    ``support(t)`` gives frame ``t``'s support points (N, 2) (the sole corners on the floor; None or
    empty where there are none); the point must lie in their hull shrunk by ``margin`` (m), and
    where it does not it is moved onto it by the path's :func:`cart_table_shift`. Frames near
    flight (:func:`near_flight` of ``on_floor`` (T, F)) keep their point where it is; the first and
    last :data:`ZMP_EDGE_FRAMES` frames are free. ``clamp(point, points, margin)`` puts a point in
    the shrunk hull: :func:`~physmodpo_core.feet.clamp_to_polygon`, or a compiled equivalent (the
    whole-body tracker passes its kernel; with the Python hull this loop was most of a track's
    set-up).
    """
    from .feet import clamp_to_polygon

    clamp = clamp_to_polygon if clamp is None else clamp

    T = len(com)
    if T < 3:
        return np.zeros((T, 2))
    zmp, lever = point_and_lever(*smoothed_path(com, fps))
    near = near_flight(on_floor, fps)
    weight = np.zeros(T)
    weight[ZMP_EDGE_FRAMES:T - ZMP_EDGE_FRAMES] = 1.0
    moved = np.zeros((T, 2))  # where the point has to go, relative to where it is
    for t in range(ZMP_EDGE_FRAMES, T - ZMP_EDGE_FRAMES):
        if near[t]:
            continue
        pts = support(t)
        if pts is not None and len(pts):
            moved[t] = clamp(zmp[t], pts, margin) - zmp[t]
    return cart_table_shift(lever, moved, weight, fps)
