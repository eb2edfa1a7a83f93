"""AMASS-style ``.npz`` clips (SMPL / SMPL-H axis-angle parameters) -> SMPL motions.

Keys: ``poses`` (T, 72 or 156) axis-angle in SMPL joint order (first 3 = global
orientation), ``trans`` (T, 3) and ``mocap_framerate`` (or ``mocap_frame_rate``).
With 156 values (SMPL-H) the body joints 0..21 are used, the hand joints
22..51 are dropped and SMPL's ``left_hand``/``right_hand`` (22, 23) get the
identity; with 72 values all 24 joints are used.

Axes: the parameters act on the SMPL body in its native axes (x left, y up,
z forward). ``up="z"`` (default) means the AMASS world is Z-up, which holds for
the AMASS releases (their global orientation already turns the body upright in
a Z-up world); ``up="y"`` is for files whose world is SMPL's own Y-up frame
(such files are turned into the Z-up project world).

The root translation in AMASS is the model origin, not the pelvis: the pelvis
lands at ``trans + R_root @ pelvis_rest`` (neutral-body rest offset; shape
parameters are ignored).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..rotations import axis_angle_to_quat, matrix_to_quat, quat_to_matrix
from ..skeleton import SMPL_TO_WORLD, smpl_skeleton
from ..types import CANONICAL_FPS, Motion, MotionError

__all__ = ["read_amass", "motion_from_smpl_params"]


def motion_from_smpl_params(poses: np.ndarray, trans: np.ndarray, fps: float, up: str = "z",
                            name: str = "", meta: dict | None = None) -> Motion:
    """SMPL parameters (T, 72|156), (T, 3) -> a :class:`Motion` on ``smpl_skeleton()`` at ``fps``."""
    poses = np.asarray(poses, dtype=np.float64)
    trans = np.asarray(trans, dtype=np.float64)
    label = name or "amass"
    if poses.ndim != 2 or poses.shape[1] not in (72, 156):
        raise MotionError(f"{label}: 'poses' must have shape (T, 72) or (T, 156), got {poses.shape}")
    if trans.shape != (poses.shape[0], 3):
        raise MotionError(f"{label}: 'trans' must have shape ({poses.shape[0]}, 3), got {trans.shape}")
    if poses.shape[0] == 0:
        raise MotionError(f"{label}: zero frames")
    if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(trans))):
        raise MotionError(f"{label}: NaN or infinite values")
    if up not in ("z", "y"):
        raise MotionError(f"{label}: up must be 'z' or 'y', got {up!r}")
    sk = smpl_skeleton()
    n_body = 24 if poses.shape[1] == 72 else 22
    aa = np.zeros((poses.shape[0], 24, 3))
    aa[:, :n_body] = poses[:, :n_body * 3].reshape(-1, n_body, 3)
    r_native = quat_to_matrix(axis_angle_to_quat(aa))  # (T, 24, 3, 3) in SMPL axes
    a = SMPL_TO_WORLD
    local = a @ r_native @ a.T  # body joints: conjugate into world-aligned joint frames
    if up == "z":
        local[:, 0] = r_native[:, 0] @ a.T
        t_world = trans
    else:
        t_world = trans @ a.T
    root_pos = t_world + np.einsum("tij,j->ti", local[:, 0], sk.offsets[0])
    return Motion(sk, float(fps), root_pos, matrix_to_quat(local), name=name, meta=dict(meta or {}))


def read_amass(path: str | Path, up: str = "z", fps: float | None = CANONICAL_FPS, ground: bool = True) -> Motion:
    """Read an AMASS ``.npz``; resampled to ``fps`` (None keeps the file's), feet put on z = 0 if ``ground``."""
    from .retarget import ground_offset

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MotionError(f"{path}: no such file") from None
    except (OSError, ValueError) as e:
        raise MotionError(f"{path}: not an npz file ({str(e).splitlines()[0] if str(e) else 'unreadable'})") from None
    for key in ("poses", "trans"):
        if key not in data:
            raise MotionError(f"{path}: missing key {key!r}")
    rate_key = next((k for k in ("mocap_framerate", "mocap_frame_rate") if k in data), None)
    if rate_key is None:
        raise MotionError(f"{path}: missing key 'mocap_framerate'")
    src_fps = float(np.asarray(data[rate_key]).reshape(-1)[0])
    if not (np.isfinite(src_fps) and src_fps > 0):
        raise MotionError(f"{path}: mocap_framerate must be positive, got {src_fps}")
    try:
        m = motion_from_smpl_params(data["poses"], data["trans"], src_fps, up=up, name=path.stem,
                                    meta={"source": path.name, "source_fps": src_fps, "dataset": "amass"})
    except MotionError as e:
        raise MotionError(f"{path}: {str(e).split(': ', 1)[-1]}") from None
    if fps is not None:
        m = m.resample(fps)
    if ground:
        shift = ground_offset(m.positions, m.world_rotations)
        m = m.replace(root_pos=m.root_pos + np.array([0.0, 0.0, shift]), meta={**m.meta, "ground_shift_m": shift})
    return m
