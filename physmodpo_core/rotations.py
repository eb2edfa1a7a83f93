"""Rotation helpers in numpy and torch.

Conventions used throughout physmodpo:

* quaternions are ``(w, x, y, z)``, unit norm, Hamilton product;
* rotation matrices act on column vectors (``v_world = R @ v_local``);
* the 6D representation (Zhou et al. 2019) is the first two *columns* of the
  rotation matrix, flattened as ``[c0x, c0y, c0z, c1x, c1y, c1z]``;
* angles are radians.

Every numpy function takes arrays with arbitrary leading batch dimensions.
The torch versions (suffix ``_t``) are differentiable and batched the same way.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "quat_normalize",
    "quat_mul",
    "quat_conj",
    "quat_rotate",
    "quat_to_matrix",
    "matrix_to_quat",
    "axis_angle_to_quat",
    "quat_to_axis_angle",
    "axis_rotation",
    "euler_to_matrix",
    "matrix_to_euler",
    "matrix_to_6d",
    "sixd_to_matrix",
    "quat_slerp",
    "quat_canonical",
    "quat_to_matrix_t",
    "matrix_to_6d_t",
    "sixd_to_matrix_t",
    "axis_angle_to_matrix_t",
]


def quat_normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    return q / np.maximum(n, 1e-12)


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Return the quaternion with non-negative ``w`` (``q`` and ``-q`` are the same rotation)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    return np.einsum("...ij,...j->...i", quat_to_matrix(q), np.asarray(v, dtype=np.float64))


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    m = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape(m.shape[:-1] + (3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Convert rotation matrices (..., 3, 3) to unit quaternions with ``w >= 0``.

    Uses the numerically stable branch on the largest of ``w, x, y, z``.
    """
    m = np.asarray(m, dtype=np.float64)
    shape = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    cand = np.stack(
        [1.0 + tr, 1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
         1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2], 1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2]],
        axis=-1,
    )
    best = np.argmax(cand, axis=-1)
    q = np.empty((m.shape[0], 4))
    for k in range(4):
        sel = best == k
        if not np.any(sel):
            continue
        r = m[sel]
        s = 2.0 * np.sqrt(np.maximum(cand[sel, k], 1e-12))
        if k == 0:
            q[sel] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s,
                               (r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 1, 0] - r[:, 0, 1]) / s], -1)
        elif k == 1:
            q[sel] = np.stack([(r[:, 2, 1] - r[:, 1, 2]) / s, 0.25 * s,
                               (r[:, 0, 1] + r[:, 1, 0]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s], -1)
        elif k == 2:
            q[sel] = np.stack([(r[:, 0, 2] - r[:, 2, 0]) / s, (r[:, 0, 1] + r[:, 1, 0]) / s,
                               0.25 * s, (r[:, 1, 2] + r[:, 2, 1]) / s], -1)
        else:
            q[sel] = np.stack([(r[:, 1, 0] - r[:, 0, 1]) / s, (r[:, 0, 2] + r[:, 2, 0]) / s,
                               (r[:, 1, 2] + r[:, 2, 1]) / s, 0.25 * s], -1)
    return quat_canonical(quat_normalize(q)).reshape(shape + (4,))


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    aa = np.asarray(aa, dtype=np.float64)
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle, with its limit 0.5 near zero
    k = np.where(angle > 1e-8, np.sin(half) / np.maximum(angle, 1e-12), 0.5 - angle**2 / 48.0)
    return np.concatenate([np.cos(half), aa * k], axis=-1)


def quat_to_axis_angle(q: np.ndarray) -> np.ndarray:
    q = quat_canonical(quat_normalize(q))
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-8, angle / np.maximum(s, 1e-12), 2.0)
    return v * k


_AXES = {"x": 0, "y": 1, "z": 2}


def axis_rotation(axis: str, angle) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about the principal axis ``"x"``, ``"y"`` or ``"z"``."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    o, z = np.ones_like(angle), np.zeros_like(angle)
    if axis == "x":
        m = [o, z, z, z, c, -s, z, s, c]
    elif axis == "y":
        m = [c, z, s, z, o, z, -s, z, c]
    elif axis == "z":
        m = [c, -s, z, s, c, z, z, z, o]
    else:
        raise ValueError(f"bad axis {axis!r}")
    return np.stack(m, axis=-1).reshape(angle.shape + (3, 3))


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic rotation from angles (..., len(order)) applied in ``order``.

    ``order="zxy"`` means ``R = Rz(a0) @ Rx(a1) @ Ry(a2)``, which is how BVH
    channel lists (``Zrotation Xrotation Yrotation``) are read.
    """
    order = order.lower()
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape[-1] != len(order) or any(a not in _AXES for a in order):
        raise ValueError(f"bad Euler order {order!r} for angles of shape {angles.shape}")
    out = np.broadcast_to(np.eye(3), angles.shape[:-1] + (3, 3)).copy()
    for i, a in enumerate(order):
        out = out @ axis_rotation(a, angles[..., i])
    return out


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Invert :func:`euler_to_matrix` for three distinct axes; returns (..., 3).

    The first and last angles lie in (-pi, pi], the middle one in [-pi/2, pi/2].
    At gimbal lock (middle angle +-pi/2) the last angle absorbs the free
    rotation; elsewhere the reconstruction is exact to rounding.
    """
    m = np.asarray(m, dtype=np.float64)
    order = order.lower()
    if len(order) != 3 or any(a not in _AXES for a in order):
        raise ValueError(f"bad Euler order {order!r}")
    i, j, k = (_AXES[a] for a in order)
    if len({i, j, k}) != 3:
        raise ValueError(f"Euler order {order!r} needs three distinct axes")
    sign = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
    # R[i, k] = sign * sin(b); R[j, k] = -sign * sin(a) cos(b); R[k, k] = cos(a) cos(b)
    cb = np.hypot(m[..., i, i], m[..., i, j])
    b = np.arctan2(sign * m[..., i, k], cb)
    a = np.arctan2(-sign * m[..., j, k], m[..., k, k])
    # the last angle from the residual rotation, so that it absorbs any error in a (gimbal lock)
    resid = np.swapaxes(axis_rotation(order[0], a) @ axis_rotation(order[1], b), -1, -2) @ m
    u, v = (k + 1) % 3, (k + 2) % 3
    c = np.arctan2(resid[..., v, u], resid[..., u, u])
    return np.stack([a, b, c], axis=-1)


def matrix_to_6d(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_matrix(d6: np.ndarray) -> np.ndarray:
    """Gram-Schmidt the two 6D columns back into a rotation matrix."""
    d6 = np.asarray(d6, dtype=np.float64)
    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / np.maximum(np.linalg.norm(a1, axis=-1, keepdims=True), 1e-12)
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    b2 = b2 / np.maximum(np.linalg.norm(b2, axis=-1, keepdims=True), 1e-12)
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions; ``t`` broadcasts against ``q[..., 0]``."""
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    lin = dot > 0.9995
    safe = np.where(lin, 1.0, sin_t)
    w0 = np.where(lin, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(lin, t, np.sin(t * theta) / safe)
    return quat_normalize(w0 * q0 + w1 * q1)


# ----------------------------------------------------------------------------- torch


def quat_to_matrix_t(q):
    import torch

    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    m = torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_6d_t(m):
    import torch

    return torch.cat([m[..., :, 0], m[..., :, 1]], dim=-1)


def sixd_to_matrix_t(d6):
    import torch

    a1, a2 = d6[..., :3], d6[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = b2 / b2.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def axis_angle_to_matrix_t(aa):
    """Rodrigues' formula, differentiable at zero (uses a Taylor expansion there)."""
    import torch

    theta2 = (aa * aa).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2.clamp_min(1e-16))
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-16))
    x, y, z = aa.unbind(-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(aa.shape[:-1] + (3, 3))
    eye = torch.eye(3, dtype=aa.dtype, device=aa.device).expand_as(k)
    return eye + a[..., None] * k + b[..., None] * (k @ k)
