"""Atomic ``.npz`` files with a JSON metadata entry, shared by the data sets and the track results."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from .types import MotionError

__all__ = ["atomic_write", "save_npz_atomic", "read_npz_with_meta"]


def atomic_write(path: str | os.PathLike, write) -> Path:
    """Make ``path`` appear whole or not at all: ``write(tmp)`` fills a temporary file beside it,
    which is then renamed over ``path`` (permissions follow the umask; the temporary file keeps
    the target's suffix, for writers that append one). Nothing is left behind on failure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_npz_atomic(path: str | Path, arrays: dict, meta: dict) -> Path:
    """Write ``arrays`` plus ``meta`` (as JSON under the key ``"meta"``) to ``path``, compressed, atomically."""

    def write(tmp: str) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays, meta=np.array(json.dumps(meta)))

    return atomic_write(path, write)


def read_npz_with_meta(path: str | Path, what: str, fmt: str) -> tuple[dict, dict]:
    """``(arrays, meta)`` of a file written by :func:`save_npz_atomic` with ``meta["format"] == fmt``.

    Every problem is a :class:`MotionError` naming the file and saying it is not a ``what``.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise MotionError(f"{path}: no such {what} file") from None
    except (OSError, ValueError, EOFError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise MotionError(f"{path}: not a {what} ({msg})") from None
    if "meta" not in arrays:
        raise MotionError(f"{path}: not a {what} (no metadata)")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except json.JSONDecodeError:
        raise MotionError(f"{path}: {what} metadata is not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise MotionError(f"{path}: unknown {what} format {found!r}")
    return arrays, meta
