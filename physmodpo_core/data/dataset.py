"""Compact motion-set storage: one ``.npz`` holding many SMPL clips.

Layout (all clips share the SMPL skeleton and one frame rate):

* ``root_pos``  (N, 3) float32, all clips' frames concatenated;
* ``rotations`` (N, 24, 4) float16 or float32 unit quaternions (w, x, y, z),
  sign-canonicalised (w >= 0); float16 is used only when the FK position
  error it causes stays under :data:`MAX_QUANT_ERROR` (measured at save time,
  stored as ``info["quantization_error_m"]``);
* ``offsets``, ``lengths`` (C,) int64: where each clip's frames start / how many;
* ``meta`` a JSON string: ``{"format", "fps", "skeleton", "info", "clips": [...]}``,
  one dict per clip (``name``, ``content``, ``style``, ``captions``, ``split``,
  ``source``, ``fit_error_mean_m`` ...: whatever the motion's ``meta`` held).

Files are written atomically (temp file + rename).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..rotations import quat_normalize
from ..npzio import read_npz_with_meta, save_npz_atomic
from ..skeleton import fk, smpl_skeleton
from ..types import Motion, MotionError

__all__ = ["save_motions", "load_motions", "dataset_info", "default_dataset_path", "load_default",
           "MAX_QUANT_ERROR", "FORMAT"]

FORMAT = "physmodpo-motions-v1"
#: Largest FK joint-position error (m) float16 rotations may introduce.
MAX_QUANT_ERROR = 1e-3


def _json_safe(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def save_motions(path: str | Path, motions: Sequence[Motion], info: Mapping | None = None,
                 allow_float16: bool = True) -> dict:
    """Write ``motions`` (SMPL, one frame rate) to ``path``; returns the stored info dict."""
    path = Path(path)
    if not motions:
        raise MotionError(f"{path}: no motions to save")
    sk = motions[0].skeleton
    fps = motions[0].fps
    for m in motions:
        if not m.skeleton.same_as(sk):
            raise MotionError(f"{path}: motion {m.name!r} uses skeleton {m.skeleton.name!r}, not {sk.name!r}")
        if abs(m.fps - fps) > 1e-9:
            raise MotionError(f"{path}: motion {m.name!r} is at {m.fps} fps, others at {fps}")
    root = np.concatenate([m.root_pos for m in motions]).astype(np.float32)
    rot = np.concatenate([m.rotations for m in motions])
    rot = quat_normalize(rot)
    rot = np.where(rot[..., :1] < 0, -rot, rot)
    lengths = np.array([m.n_frames for m in motions], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)

    ref, _ = fk(sk, root.astype(np.float64), rot)
    rot32 = rot.astype(np.float32)
    stored = rot32
    q_err = float(np.abs(fk(sk, root.astype(np.float64), rot32.astype(np.float64))[0] - ref).max())
    if allow_float16:
        rot16 = rot.astype(np.float16)
        err16 = float(np.linalg.norm(fk(sk, root.astype(np.float64), rot16.astype(np.float64))[0] - ref,
                                     axis=-1).max())
        if err16 < MAX_QUANT_ERROR:
            stored, q_err = rot16, err16
    info = dict(info or {})
    info.update({"clips": len(motions), "frames": int(lengths.sum()), "fps": fps,
                 "rotation_dtype": str(stored.dtype), "quantization_error_m": q_err})
    clips = []
    for m in motions:
        c = {"name": m.name}
        c.update(_json_safe(dict(m.meta)))
        clips.append(c)
    meta = {"format": FORMAT, "fps": fps, "skeleton": sk.name, "info": _json_safe(info), "clips": clips}
    save_npz_atomic(path, {"root_pos": root, "rotations": stored, "offsets": offsets, "lengths": lengths}, meta)
    return info


def _read(path: Path) -> tuple[dict, dict]:
    arrays, meta = read_npz_with_meta(path, "motion dataset", FORMAT)
    need = {"root_pos", "rotations", "offsets", "lengths"}
    if not need <= set(arrays):
        raise MotionError(f"{path}: not a motion dataset (missing {', '.join(sorted(need - set(arrays)))})")
    n = len(meta["clips"])
    if len(arrays["offsets"]) != n or len(arrays["lengths"]) != n:
        raise MotionError(f"{path}: clip table and metadata disagree")
    return arrays, meta


def load_motions(path: str | Path, split: str | None = None) -> list[Motion]:
    """Read a dataset written by :func:`save_motions` (optionally only one split)."""
    path = Path(path)
    arrays, meta = _read(path)
    sk = smpl_skeleton()
    if meta.get("skeleton") != sk.name:
        raise MotionError(f"{path}: skeleton {meta.get('skeleton')!r} is not supported")
    root = arrays["root_pos"].astype(np.float64)
    rot = arrays["rotations"].astype(np.float64)
    out = []
    for c, o, n in zip(meta["clips"], arrays["offsets"], arrays["lengths"]):
        if split is not None and c.get("split") != split:
            continue
        o, n = int(o), int(n)
        if o < 0 or n <= 0 or o + n > root.shape[0]:
            raise MotionError(f"{path}: clip {c.get('name')!r} points outside the frame arrays")
        m_meta = {k: v for k, v in c.items() if k != "name"}
        out.append(Motion(sk, float(meta["fps"]), root[o:o + n], rot[o:o + n], name=c.get("name", ""), meta=m_meta))
    return out


def dataset_info(path: str | Path) -> dict:
    """Counts: clips, frames, hours, per content label, per style, per split."""
    path = Path(path)
    arrays, meta = _read(path)
    fps = float(meta["fps"])
    lengths = arrays["lengths"]
    clips = meta["clips"]
    frames_per_split: Counter = Counter()
    for c, n in zip(clips, lengths):
        frames_per_split[c.get("split", "")] += int(n)
    return {
        "path": str(path),
        "clips": len(clips),
        "frames": int(lengths.sum()),
        "fps": fps,
        "hours": float(lengths.sum() / fps / 3600.0),
        "per_content": dict(sorted(Counter(str(c.get("content", "")) for c in clips).items())),
        "per_style": dict(sorted(Counter(str(c.get("style", "")) for c in clips).items())),
        "per_split": dict(sorted(Counter(str(c.get("split", "")) for c in clips).items())),
        "frames_per_split": dict(sorted(frames_per_split.items())),
        "per_source": dict(sorted(Counter(str(c.get("dataset", c.get("source_set", ""))) for c in clips).items())),
        "info": meta.get("info", {}),
    }


def default_dataset_path() -> Path:
    """The embedded Bandai-Namco subset (``physmodpo_data/bandai_namco_default.npz``)."""
    from physmodpo_data import default_path

    return default_path()


def load_default(split: str | None = None) -> list[Motion]:
    """The embedded default dataset as SMPL motions at 30 fps (optionally one split)."""
    p = default_dataset_path()
    if not p.exists():
        raise MotionError(f"{p}: the embedded dataset is missing; rebuild it with `physmodpo data build-default`")
    return load_motions(p, split=split)
