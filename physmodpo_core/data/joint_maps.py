"""Joint maps: which source joint gives each SMPL joint's position, in what units and axes.

A :class:`JointMap` names, per SMPL joint, the source joint whose global
position the SMPL joint should follow (not every SMPL joint needs one; missing
``spine1``/``spine2``/``spine3`` are interpolated along pelvis -> spine -> neck
by :func:`map_positions`). It also gives the source's length unit (metres per
unit, cm -> 0.01), its up axis and its forward axis:

* ``up``: ``"y"`` (Y-up sources are turned to the Z-up world), ``"z"``, or a signed axis (``"-y"``).
* ``forward``: ``"auto"`` turns the source about its up axis so the body faces
  +X at the first frame (facing = left x up, left from the hips and shoulders);
  a signed axis (``"+z"``) maps that source axis to +X for every clip.

Built-in maps: ``bandai`` (Bandai-Namco-Research-Motiondataset) and ``cmu``
(the CMU BVH conversions; both the MotionBuilder-friendly naming
``LeftUpLeg/LeftLeg/LeftFoot/LeftArm...`` and the 3dsMax-friendly naming
``LeftHip/LeftKnee/LeftAnkle/LeftShoulder...`` are accepted, the variant is
picked by which names the file holds). User maps come from YAML files with the
same fields::

    name: mine
    unit: 0.01          # metres per source unit
    up: y
    forward: auto
    joints: {pelvis: Hips, left_hip: LThigh, ...}
    weights: {pelvis: 0.5}           # optional, default 1
    alternatives: [{pelvis: root, ...}]   # optional other namings
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..skeleton import SMPL_JOINTS, smpl_skeleton
from ..types import MotionError

__all__ = ["JointMap", "BANDAI", "CMU", "BUILTIN_MAPS", "get_joint_map", "load_joint_map",
           "map_positions", "SPINE_WEIGHT"]

#: Weight of the interpolated spine targets relative to directly mapped joints.
SPINE_WEIGHT = 0.3

_LEG_SETS = (("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle"))


def _axis_vec(spec: str, what: str, source: str) -> np.ndarray:
    s = spec.strip().lower()
    sign = -1.0 if s.startswith("-") else 1.0
    s = s.lstrip("+-")
    if s not in ("x", "y", "z"):
        raise MotionError(f"{source}: {what} must be x, y or z (optionally signed), got {spec!r}")
    v = np.zeros(3)
    v["xyz".index(s)] = sign
    return v


@dataclass(frozen=True)
class JointMap:
    """Where each SMPL joint's target comes from in a source skeleton."""

    name: str
    joints: Mapping[str, str]
    unit: float = 1.0
    up: str = "y"
    forward: str = "auto"
    weights: Mapping[str, float] = field(default_factory=dict)
    alternatives: tuple[Mapping[str, str], ...] = ()
    fps: float | None = None  # nominal frame rate of the source (informational)

    def __post_init__(self) -> None:
        src = self.name
        for variant in (self.joints, *self.alternatives):
            for k in variant:
                if k not in SMPL_JOINTS:
                    raise MotionError(f"{src}: {k!r} is not an SMPL joint (expected one of {', '.join(SMPL_JOINTS)})")
            if not any(all(j in variant for j in leg) for leg in _LEG_SETS):
                raise MotionError(f"{src}: a joint map needs at least one full leg (hip, knee, ankle) for scaling")
        for k, w in self.weights.items():
            if k not in SMPL_JOINTS:
                raise MotionError(f"{src}: weight for unknown SMPL joint {k!r}")
            if not (np.isfinite(w) and w >= 0):
                raise MotionError(f"{src}: weight of {k!r} must be >= 0, got {w}")
        if not (np.isfinite(self.unit) and self.unit > 0):
            raise MotionError(f"{src}: unit must be a positive number of metres, got {self.unit}")
        _axis_vec(self.up, "up", src)
        if self.forward != "auto":
            f = _axis_vec(self.forward, "forward", src)
            if abs(float(f @ _axis_vec(self.up, "up", src))) > 0.5:
                raise MotionError(f"{src}: forward axis {self.forward!r} is the up axis")

    def resolve(self, source_joints: Sequence[str], file: str) -> dict[str, str]:
        """Pick the naming variant the file uses; SMPL joint -> source joint name.

        Raises :class:`MotionError` naming the file and the first missing joint of
        the variant that matches best.
        """
        present = set(source_joints)
        variants = (self.joints, *self.alternatives)
        for v in variants:
            if all(name in present for name in v.values()):
                return dict(v)
        best = max(variants, key=lambda v: sum(n in present for n in v.values()))
        missing = [n for n in best.values() if n not in present]
        raise MotionError(f"{file}: joint map {self.name!r} names joint {missing[0]!r}, "
                          f"which the file does not have")

    def weight(self, smpl_joint: str) -> float:
        return float(self.weights.get(smpl_joint, 1.0))


BANDAI = JointMap(
    name="bandai",
    unit=0.01,
    up="y",
    forward="auto",
    fps=30.0,
    joints={
        "spine3": "Chest",
        "neck": "Neck",
        "head": "Head",
        "left_hip": "UpperLeg_L", "left_knee": "LowerLeg_L", "left_ankle": "Foot_L", "left_foot": "Toes_L",
        "right_hip": "UpperLeg_R", "right_knee": "LowerLeg_R", "right_ankle": "Foot_R", "right_foot": "Toes_R",
        "left_shoulder": "UpperArm_L", "left_elbow": "LowerArm_L",
        "left_wrist": "Hand_L",
        "right_shoulder": "UpperArm_R", "right_elbow": "LowerArm_R",
        "right_wrist": "Hand_R",
    },
    # Not mapped on purpose: the Bandai Hips joint sits at hip-joint height (SMPL's
    # pelvis is ~9 cm above it) and Shoulder_L/_R sit on the sternum (SMPL's collars
    # ~8 cm further out); the hips and upper arms place those SMPL joints instead.
    # Bandai's Head joint lies straight along its neck, where SMPL's head joint sits ~38 degrees
    # forward of it: matching that direction would pitch every head back, so the head is read
    # (and reported) but not fitted; the neck keeps its neutral pose.
    weights={"spine3": 0.3, "head": 0.0},
)

_CMU_MB = {
    "pelvis": "Hips",
    "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1",
    "neck": "Neck", "head": "Head",
    "left_hip": "LeftUpLeg", "left_knee": "LeftLeg", "left_ankle": "LeftFoot", "left_foot": "LeftToeBase",
    "right_hip": "RightUpLeg", "right_knee": "RightLeg", "right_ankle": "RightFoot", "right_foot": "RightToeBase",
    "left_collar": "LeftShoulder", "left_shoulder": "LeftArm", "left_elbow": "LeftForeArm", "left_wrist": "LeftHand",
    "right_collar": "RightShoulder", "right_shoulder": "RightArm", "right_elbow": "RightForeArm",
    "right_wrist": "RightHand",
}
_CMU_MAX = {
    "pelvis": "Hips",
    "neck": "Neck", "head": "Head",
    "left_hip": "LeftHip", "left_knee": "LeftKnee", "left_ankle": "LeftAnkle", "left_foot": "LeftToe",
    "right_hip": "RightHip", "right_knee": "RightKnee", "right_ankle": "RightAnkle", "right_foot": "RightToe",
    "left_collar": "LeftCollar", "left_shoulder": "LeftShoulder", "left_elbow": "LeftElbow", "left_wrist": "LeftWrist",
    "right_collar": "RightCollar", "right_shoulder": "RightShoulder", "right_elbow": "RightElbow",
    "right_wrist": "RightWrist",
}

CMU = JointMap(
    name="cmu",
    # CMU ASF/BVH length unit: 1/0.45 inch (the scale to SMPL size is refit per clip anyway).
    unit=0.0254 / 0.45,
    up="y",
    forward="auto",
    fps=120.0,
    joints=_CMU_MB,
    alternatives=(_CMU_MAX,),
    weights={"pelvis": 0.5, "spine1": 0.3, "spine2": 0.3, "spine3": 0.3, "left_collar": 0.3, "right_collar": 0.3},
)

BUILTIN_MAPS: dict[str, JointMap] = {"bandai": BANDAI, "cmu": CMU}


def load_joint_map(path: str | Path) -> JointMap:
    """Read a YAML joint map (see the module docstring for the fields)."""
    import yaml

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MotionError(f"{path}: no such joint map file") from None
    except yaml.YAMLError as e:
        raise MotionError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(raw, dict):
        raise MotionError(f"{path}: a joint map must be a mapping")
    known = {"name", "unit", "up", "forward", "joints", "weights", "alternatives", "fps"}
    extra = sorted(set(raw) - known)
    if extra:
        raise MotionError(f"{path}: unknown joint map field {extra[0]!r}")
    joints = raw.get("joints")
    if not isinstance(joints, dict) or not joints:
        raise MotionError(f"{path}: 'joints' must map SMPL joint names to source joint names")
    alts = raw.get("alternatives") or []
    if not isinstance(alts, list) or not all(isinstance(a, dict) for a in alts):
        raise MotionError(f"{path}: 'alternatives' must be a list of joint mappings")
    try:
        unit = float(raw.get("unit", 1.0))
        weights = {str(k): float(v) for k, v in (raw.get("weights") or {}).items()}
        fps = raw.get("fps")
        fps = None if fps is None else float(fps)
    except (TypeError, ValueError):
        raise MotionError(f"{path}: unit, weights and fps must be numbers") from None
    try:
        return JointMap(
            name=str(path),
            joints={str(k): str(v) for k, v in joints.items()},
            unit=unit,
            up=str(raw.get("up", "y")),
            forward=str(raw.get("forward", "auto")),
            weights=weights,
            alternatives=tuple({str(k): str(v) for k, v in a.items()} for a in alts),
            fps=fps,
        )
    except MotionError:
        raise


def get_joint_map(spec: "str | Path | JointMap") -> JointMap:
    """A built-in map by name (``bandai``, ``cmu``), a YAML file path, or a JointMap."""
    if isinstance(spec, JointMap):
        return spec
    s = str(spec)
    if s in BUILTIN_MAPS:
        return BUILTIN_MAPS[s]
    if s.endswith((".yaml", ".yml")) or Path(s).exists():
        return load_joint_map(s)
    raise MotionError(f"{s}: unknown skeleton map (built-in: {', '.join(BUILTIN_MAPS)}; or a MAP.yaml file)")


def _source_to_world(jmap: JointMap, first: dict[str, np.ndarray]) -> np.ndarray:
    """Rotation (3, 3) taking source axes (after unit scaling) to the world: rows = fwd, left, up."""
    up = _axis_vec(jmap.up, "up", jmap.name)
    if jmap.forward != "auto":
        fwd = _axis_vec(jmap.forward, "forward", jmap.name)
        fwd = fwd - (fwd @ up) * up
    else:
        left = np.zeros(3)
        for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder"), ("left_collar", "right_collar")):
            if a in first and b in first:
                left = left + (first[a] - first[b])
        left = left - (left @ up) * up
        if np.linalg.norm(left) < 1e-9:
            raise MotionError(f"{jmap.name}: cannot find the facing direction (no left/right joint pairs)")
        left = left / np.linalg.norm(left)
        fwd = np.cross(left, up)
    fwd = fwd / np.linalg.norm(fwd)
    left = np.cross(up, fwd)
    return np.stack([fwd, left, up])


def map_positions(jmap: JointMap, joint_names: Sequence[str], positions: np.ndarray,
                  file: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source global positions (F, K, 3) -> SMPL targets in world metres (Z up, X forward).

    Returns ``(targets (F, 24, 3), weights (24,), direct (24,) bool)``: ``direct``
    marks joints taken from the source; interpolated spine joints get
    ``SPINE_WEIGHT``; joints without a target have weight 0 (and zero targets).
    """
    names = jmap.resolve(joint_names, file)
    index = {n: i for i, n in enumerate(joint_names)}
    positions = np.asarray(positions, dtype=np.float64) * jmap.unit
    n_f = positions.shape[0]
    first = {k: positions[0, index[v]] for k, v in names.items()}
    rot = _source_to_world(jmap, first)
    targets = np.zeros((n_f, len(SMPL_JOINTS), 3))
    weights = np.zeros(len(SMPL_JOINTS))
    direct = np.zeros(len(SMPL_JOINTS), dtype=bool)
    for k, v in names.items():
        j = SMPL_JOINTS.index(k)
        targets[:, j] = positions[:, index[v]] @ rot.T
        weights[j] = jmap.weight(k)
        direct[j] = True
    _interpolate_spine(targets, weights, direct)
    return targets, weights, direct


def _interpolate_spine(targets: np.ndarray, weights: np.ndarray, direct: np.ndarray) -> None:
    """Fill missing spine1/2/3 on the pelvis..neck chain, by SMPL rest arc length."""
    chain = [SMPL_JOINTS.index(n) for n in ("pelvis", "spine1", "spine2", "spine3", "neck")]
    sk = smpl_skeleton()
    lengths = np.linalg.norm(sk.offsets[chain[1:]], axis=-1)
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    known = [i for i, j in enumerate(chain) if direct[j]]
    for i, j in enumerate(chain):
        if direct[j]:
            continue
        lo = [k for k in known if k < i]
        hi = [k for k in known if k > i]
        if not lo or not hi:
            continue
        a, b = lo[-1], hi[0]
        t = (arc[i] - arc[a]) / (arc[b] - arc[a])
        targets[:, j] = (1 - t) * targets[:, chain[a]] + t * targets[:, chain[b]]
        weights[j] = SPINE_WEIGHT


def bvh_targets(path, jmap: "JointMap | str") -> dict:
    """Read a BVH file and map it: a clip dict for :func:`~physmodpo_core.data.retarget.retarget_many`."""
    from .bvh import read_bvh

    jmap = get_joint_map(jmap)
    bvh = read_bvh(path)
    pos, _ = bvh.fk()
    targets, weights, direct = map_positions(jmap, bvh.joint_names, pos, bvh.name)
    return {"targets": targets, "weights": weights, "direct": direct, "fps": bvh.fps,
            "name": Path(path).stem, "meta": {"source": Path(path).name, "source_fps": bvh.fps,
                                               "skeleton_map": jmap.name}}
