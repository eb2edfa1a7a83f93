"""DeepMimic ``humanoid3d_*.txt`` clips (shipped with PyBullet) -> SMPL.

A clip is JSON with ``"Frames"``: each row is ``[duration, root_pos(3),
root_quat(4 w,x,y,z), chest(4), neck(4), right_hip(4), right_knee(1),
right_ankle(4), right_shoulder(4), right_elbow(1), left_hip(4), left_knee(1),
left_ankle(4), left_shoulder(4), left_elbow(1)]`` (44 numbers); quaternions are
local to the parent link, knees and elbows are angles (radians) about the
link's z axis. The DeepMimic frame is Y up, X forward, Z to the body's right.

The rest offsets come from PyBullet's ``humanoid/humanoid.urdf`` (read at run
time from ``pybullet_data``; DeepMimic loads it with ``globalScaling=0.25``).
Forward kinematics gives global joint positions, plus two virtual points (a
head point above the neck and a toe point at the front of each foot box),
which then go through the same SMPL fit as BVH files.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import numpy as np

from ..rotations import quat_to_matrix
from ..types import MotionError
from .joint_maps import JointMap, map_positions

__all__ = ["DEEPMIMIC_JOINTS", "DEEPMIMIC_MAP", "pybullet_motion_files", "read_deepmimic", "deepmimic_targets",
           "humanoid3d_offsets", "URDF_SCALE", "import_deepmimic"]

#: Joints in the order of a DeepMimic humanoid3d frame, with their number of values.
DEEPMIMIC_JOINTS = (
    ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4),
    ("right_shoulder", 4), ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4),
    ("left_shoulder", 4), ("left_elbow", 1),
)
_PARENT = {
    "chest": "root", "neck": "chest", "right_hip": "root", "right_knee": "right_hip", "right_ankle": "right_knee",
    "right_shoulder": "chest", "right_elbow": "right_shoulder", "right_wrist": "right_elbow",
    "left_hip": "root", "left_knee": "left_hip", "left_ankle": "left_knee", "left_shoulder": "chest",
    "left_elbow": "left_shoulder", "left_wrist": "left_elbow",
}
#: DeepMimic's scaling of the URDF.
URDF_SCALE = 0.25
#: Virtual points in their link's frame (URDF units): head centre-ish and toe at the front of the foot box.
_VIRTUAL = {"head": ("neck", (0.0, 0.35, 0.0)), "right_toe": ("right_ankle", (0.45, -0.15, 0.0)),
            "left_toe": ("left_ankle", (0.45, -0.15, 0.0))}

DEEPMIMIC_MAP = JointMap(
    name="deepmimic-humanoid3d",
    unit=1.0,
    up="y",
    forward="auto",
    joints={
        "spine2": "chest", "neck": "neck", "head": "head",
        "left_hip": "left_hip", "left_knee": "left_knee", "left_ankle": "left_ankle", "left_foot": "left_toe",
        "right_hip": "right_hip", "right_knee": "right_knee", "right_ankle": "right_ankle", "right_foot": "right_toe",
        "left_shoulder": "left_shoulder", "left_elbow": "left_elbow", "left_wrist": "left_wrist",
        "right_shoulder": "right_shoulder", "right_elbow": "right_elbow", "right_wrist": "right_wrist",
    },
    # the humanoid3d torso is proportioned differently from SMPL's: follow the limbs
    weights={"spine2": 0.3, "neck": 0.3, "head": 0.3},
)


def _pybullet_data() -> Path:
    try:
        import pybullet_data
    except ImportError:
        raise MotionError("pybullet_data is not installed (pip install pybullet)") from None
    return Path(pybullet_data.getDataPath())


def pybullet_motion_files() -> list[Path]:
    """Every ``humanoid3d_*.txt`` clip PyBullet ships."""
    return sorted((_pybullet_data() / "data" / "motions").glob("humanoid3d_*.txt"))


@lru_cache(maxsize=1)
def humanoid3d_offsets(urdf: str | None = None) -> dict[str, np.ndarray]:
    """Joint origin of each link relative to its parent, metres (DeepMimic frame)."""
    path = Path(urdf) if urdf else _pybullet_data() / "humanoid" / "humanoid.urdf"
    try:
        root = ET.fromstring(path.read_text(encoding="utf-8", errors="replace").replace("\x00", "").strip())
    except (OSError, ET.ParseError) as e:
        raise MotionError(f"{path}: cannot read the humanoid3d model ({e})") from None
    out = {}
    for joint in root.iter("joint"):
        child = joint.find("child")
        origin = joint.find("origin")
        if child is None or origin is None:
            continue
        xyz = [float(v) for v in re.split(r"\s+", origin.get("xyz", "0 0 0").strip())]
        out[child.get("link")] = np.array(xyz) * URDF_SCALE
    missing = [j for j in _PARENT if j not in out]
    if missing:
        raise MotionError(f"{path}: the humanoid model lacks link {missing[0]!r}")
    return out


def _rz(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    m = np.zeros(angle.shape + (3, 3))
    m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1], m[..., 2, 2] = c, -s, s, c, 1.0
    return m


def read_deepmimic(path: str | Path) -> tuple[list[str], np.ndarray, float]:
    """Global positions of a DeepMimic clip: ``(joint_names, positions (F, K, 3), fps)``."""
    path = Path(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MotionError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise MotionError(f"{path}: not a DeepMimic motion (invalid JSON)") from None
    frames = raw.get("Frames") if isinstance(raw, dict) else None
    if not isinstance(frames, list) or not frames:
        raise MotionError(f"{path}: no frames (expected a non-empty \"Frames\" list)")
    try:
        data = np.array(frames, dtype=np.float64)
    except (ValueError, TypeError):
        raise MotionError(f"{path}: frames of different lengths or non-numbers") from None
    width = 8 + sum(n for _, n in DEEPMIMIC_JOINTS)
    if data.ndim != 2 or data.shape[1] != width:
        raise MotionError(f"{path}: each frame needs {width} values, got {data.shape[-1] if data.ndim == 2 else '?'}")
    if not np.all(np.isfinite(data)):
        raise MotionError(f"{path}: frames hold NaN or infinite values")
    dur = data[:-1, 0] if data.shape[0] > 1 else data[:, 0]
    dt = float(np.median(dur))
    if not dt > 0:
        raise MotionError(f"{path}: frame durations must be positive")
    fps = 1.0 / dt
    if abs(fps - round(fps)) < 0.01 * fps:
        fps = float(round(fps))
    offs = humanoid3d_offsets()
    glob = {"root": quat_to_matrix(data[:, 4:8])}
    pos = {"root": data[:, 1:4]}
    col = 8
    local = {}
    for name, k in DEEPMIMIC_JOINTS:
        v = data[:, col:col + k]
        col += k
        local[name] = quat_to_matrix(v) if k == 4 else _rz(v[:, 0])
    for name in ("chest", "neck", "right_hip", "right_knee", "right_ankle", "right_shoulder", "right_elbow",
                 "right_wrist", "left_hip", "left_knee", "left_ankle", "left_shoulder", "left_elbow", "left_wrist"):
        p = _PARENT[name]
        pos[name] = pos[p] + np.einsum("nij,j->ni", glob[p], offs[name])
        glob[name] = glob[p] @ local[name] if name in local else glob[p]
    for name, (link, off) in _VIRTUAL.items():
        pos[name] = pos[link] + np.einsum("nij,j->ni", glob[link], np.array(off) * URDF_SCALE)
    names = list(pos)
    return names, np.stack([pos[k] for k in names], axis=1), fps


def deepmimic_targets(path: str | Path) -> dict:
    """A clip dict for :func:`~physmodpo_core.data.retarget.retarget_many`."""
    path = Path(path)
    names, positions, fps = read_deepmimic(path)
    targets, weights, direct = map_positions(DEEPMIMIC_MAP, names, positions, str(path))
    content = path.stem[len("humanoid3d_"):] if path.stem.startswith("humanoid3d_") else path.stem
    return {"targets": targets, "weights": weights, "direct": direct, "fps": fps, "name": path.stem,
            "meta": {"source": path.name, "source_fps": fps, "content": content, "style": "normal",
                     "dataset": "deepmimic"}}


def import_deepmimic(paths: Sequence[str | Path] | None = None, iters: int = 150):
    """Import DeepMimic clips (default: all PyBullet ships); list of ``(Motion, FitReport)``."""
    from .captions import make_captions
    from .retarget import retarget_many

    paths = list(paths) if paths else pybullet_motion_files()
    clips = [deepmimic_targets(p) for p in paths]
    for c in clips:
        try:
            c["meta"]["captions"] = make_captions(c["meta"]["content"], "normal", key=c["name"])
        except KeyError:
            c["meta"]["captions"] = [f"a person does a {c['meta']['content'].replace('_', ' ')} motion"]
    return [r for c in clips for r in retarget_many([c], iters=iters)]
