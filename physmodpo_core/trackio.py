"""Saving and loading one :class:`~physmodpo_core.types.TrackResult` as a single ``.npz``.

Layout (format ``physmodpo-trackresult-v1``), all arrays float64 unless noted:

* ``reference.root_pos`` (T, 3), ``reference.rotations`` (T, J, 4), ``reference.extra.<i>``;
* ``motion.root_pos``, ``motion.rotations``, ``motion.extra.<i>`` (the realised motion);
* ``<which>.skeleton.parents`` (J,) int64 and ``<which>.skeleton.offsets`` (J, 3), so that
  robot skeletons round-trip too (the SMPL skeleton comes back as the shared
  :func:`~physmodpo_core.skeleton.smpl_skeleton` object);
* ``diag.<i>``: one per diagnostic, dtype kept (bool contact flags stay bool);
* ``meta``: a JSON string with the format, the skeleton names and joint names, names,
  frame rates and ``meta`` of both motions, the extra and diagnostic keys (in order),
  ``success``, ``failure_reason``, ``failure_frame``, ``assist_impulse`` and ``info``.

``info`` and the motions' ``meta`` round-trip through JSON (tuples come back as lists,
numpy scalars as Python numbers, anything else not JSON-able as its ``str``).
Files are written atomically (temp file in the same folder + rename), so a reader
never sees half a file and an interrupted run leaves none behind.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .npzio import read_npz_with_meta, save_npz_atomic
from .skeleton import Skeleton, smpl_skeleton
from .types import Motion, MotionError, TrackResult

__all__ = ["FORMAT", "exact_motion", "save_track_result", "load_track_result", "read_track_meta", "track_results_equal",
           "is_track_result_file"]

FORMAT = "physmodpo-trackresult-v1"


def _plain(v: Any) -> Any:
    """A JSON-ready copy of ``v``."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def _pack_motion(prefix: str, m: Motion, arrays: dict) -> dict:
    sk = m.skeleton
    arrays[f"{prefix}.root_pos"] = np.asarray(m.root_pos, dtype=np.float64)
    arrays[f"{prefix}.rotations"] = np.asarray(m.rotations, dtype=np.float64)
    arrays[f"{prefix}.skeleton.parents"] = np.asarray(sk.parents, dtype=np.int64)
    arrays[f"{prefix}.skeleton.offsets"] = np.asarray(sk.offsets, dtype=np.float64)
    keys = list(m.extras)
    for i, k in enumerate(keys):
        arrays[f"{prefix}.extra.{i}"] = np.asarray(m.extras[k])
    return {"name": m.name, "fps": m.fps, "meta": _plain(dict(m.meta)), "extras": keys,
            "skeleton": {"name": sk.name, "joint_names": list(sk.joint_names)}}


def save_track_result(path: str | Path, result: TrackResult) -> Path:
    """Write ``result`` to ``path`` (``.npz``) atomically; returns the path."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    diag_keys = list(result.diagnostics)
    for i, k in enumerate(diag_keys):
        arrays[f"diag.{i}"] = np.asarray(result.diagnostics[k])
    meta = {
        "format": FORMAT,
        "reference": _pack_motion("reference", result.reference, arrays),
        "motion": _pack_motion("motion", result.motion, arrays),
        "diagnostics": diag_keys,
        "success": bool(result.success),
        "failure_reason": str(result.failure_reason),
        "failure_frame": int(result.failure_frame),
        "assist_impulse": float(result.assist_impulse),
        "info": _plain(dict(result.info)),
    }
    for k, a in arrays.items():
        if a.dtype == object:
            raise ValueError(f"track result {result.reference.name!r}: {k} is not a numeric array")
    return save_npz_atomic(path, arrays, meta)


def _read(path: Path) -> tuple[dict, dict]:
    return read_npz_with_meta(path, "track result", FORMAT)


def is_track_result_file(path: str | Path) -> bool:
    """True when ``path`` is a readable track-result file (False for motion datasets and junk)."""
    try:
        _read(Path(path))
    except MotionError:
        return False
    return True


def read_track_meta(path: str | Path) -> dict:
    """The JSON metadata of a saved result (cheap: no motion is rebuilt)."""
    return _read(Path(path))[1]


def _skeleton(prefix: str, arrays: dict, desc: dict, cache: dict) -> Skeleton:
    names = tuple(desc["joint_names"])
    parents = tuple(int(p) for p in arrays[f"{prefix}.skeleton.parents"])
    offsets = arrays[f"{prefix}.skeleton.offsets"]
    candidate = Skeleton(desc["name"], names, parents, offsets)
    smpl = smpl_skeleton()
    if candidate.name == smpl.name and candidate.same_as(smpl):
        return smpl
    for sk in cache.values():  # reference and motion share one skeleton object when they can
        if sk.name == candidate.name and sk.same_as(candidate):
            return sk
    cache[prefix] = candidate
    return candidate


def exact_motion(skeleton: Skeleton, fps: float, root_pos, rotations, **kwargs) -> Motion:
    """A :class:`Motion` holding ``rotations`` bit for bit.

    ``Motion`` re-normalises its quaternions, which moves already-unit ones by an ulp;
    arrays that came out of a Motion are put back unchanged after validation.
    """
    m = Motion(skeleton, fps, root_pos, rotations, **kwargs)
    rot = np.array(rotations, dtype=np.float64, copy=True)
    if np.allclose(rot, m.rotations, rtol=0.0, atol=1e-12):
        rot.setflags(write=False)
        object.__setattr__(m, "rotations", rot)
    return m


def _unpack_motion(prefix: str, arrays: dict, desc: dict, cache: dict) -> Motion:
    sk = _skeleton(prefix, arrays, desc["skeleton"], cache)
    extras = {k: arrays[f"{prefix}.extra.{i}"] for i, k in enumerate(desc["extras"])}
    return exact_motion(sk, float(desc["fps"]), arrays[f"{prefix}.root_pos"], arrays[f"{prefix}.rotations"],
                        name=desc["name"], meta=desc["meta"], extras=extras)


def load_track_result(path: str | Path) -> TrackResult:
    """Read a file written by :func:`save_track_result` (raises ``MotionError`` for a bad file)."""
    path = Path(path)
    arrays, meta = _read(path)
    try:
        cache: dict = {}
        ref = _unpack_motion("reference", arrays, meta["reference"], cache)
        mot = _unpack_motion("motion", arrays, meta["motion"], cache)
        diag = {k: arrays[f"diag.{i}"] for i, k in enumerate(meta["diagnostics"])}
        return TrackResult(reference=ref, motion=mot, success=bool(meta["success"]),
                           failure_reason=str(meta["failure_reason"]), failure_frame=int(meta["failure_frame"]),
                           diagnostics=diag, assist_impulse=float(meta["assist_impulse"]), info=dict(meta["info"]))
    except (KeyError, TypeError, ValueError) as e:
        raise MotionError(f"{path}: malformed track result ({type(e).__name__}: {e})") from None


def _motions_equal(a: Motion, b: Motion) -> bool:
    return (a.skeleton.name == b.skeleton.name and a.skeleton.same_as(b.skeleton) and a.fps == b.fps
            and a.name == b.name and np.array_equal(a.root_pos, b.root_pos)
            and np.array_equal(a.rotations, b.rotations) and list(a.extras) == list(b.extras)
            and all(np.array_equal(a.extras[k], b.extras[k]) for k in a.extras)
            and _plain(dict(a.meta)) == _plain(dict(b.meta)))


def track_results_equal(a: TrackResult, b: TrackResult, *, compare_info: bool = True,
                        ignore_info: tuple[str, ...] = ("wall_seconds", "controller_seconds", "physics_seconds",
                                                        "lookahead_seconds")) -> bool:
    """Exact equality of two results: every array bit for bit, the scalars, and ``info`` as JSON.

    Timing entries named in ``ignore_info`` are left out of the ``info`` comparison
    (they differ between two runs of the same deterministic tracker).
    """
    if not (_motions_equal(a.reference, b.reference) and _motions_equal(a.motion, b.motion)):
        return False
    if (a.success, a.failure_reason, a.failure_frame, a.assist_impulse) != \
            (b.success, b.failure_reason, b.failure_frame, b.assist_impulse):
        return False
    if list(a.diagnostics) != list(b.diagnostics):
        return False
    if not all(np.array_equal(np.asarray(a.diagnostics[k]), np.asarray(b.diagnostics[k])) for k in a.diagnostics):
        return False
    if compare_info:
        ia = {k: v for k, v in _plain(dict(a.info)).items() if k not in ignore_info}
        ib = {k: v for k, v in _plain(dict(b.info)).items() if k not in ignore_info}
        return ia == ib
    return True
