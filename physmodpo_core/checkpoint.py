"""Model checkpoints: safetensors weights plus a JSON config beside them, written atomically.

The config records the weights' SHA-256, so that a damaged or swapped file is caught on
load with a one-line error instead of a shape mismatch deep inside torch.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

__all__ = ["sha256_file", "save_checkpoint", "read_checkpoint"]


def sha256_file(path: str | os.PathLike) -> str:
    """Hex SHA-256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def save_checkpoint(target: str | os.PathLike, tensors: dict, config: dict,
                    metadata: dict | None = None) -> Path:
    """Write ``target`` (.safetensors) and its ``.json`` config atomically (temp files, then rename)."""
    from safetensors.torch import save_file

    target = Path(target)
    if target.suffix != ".safetensors":
        target = target.with_suffix(".safetensors")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_w = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    fd, tmp_c = tempfile.mkstemp(prefix=f".{target.stem}.json.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    try:
        save_file({k: v.detach().contiguous().clone() for k, v in tensors.items()}, tmp_w,
                  metadata=metadata or {"format": str(config.get("format", ""))})
        config = dict(config, sha256=sha256_file(Path(tmp_w)))
        Path(tmp_c).write_text(json.dumps(config, indent=1) + "\n")
        umask = os.umask(0)
        os.umask(umask)
        for t in (tmp_w, tmp_c):
            os.chmod(t, 0o666 & ~umask)
        os.replace(tmp_w, target)
        os.replace(tmp_c, target.with_suffix(".json"))
    finally:
        for t in (tmp_w, tmp_c):
            if os.path.exists(t):
                os.unlink(t)
    return target


def read_checkpoint(path: str | os.PathLike, fmt: str, what: str, hint: str) -> tuple[dict, dict]:
    """``(tensors, config)`` of a checkpoint written by :func:`save_checkpoint`; one-line ValueErrors."""
    p = Path(path)
    if p.suffix == ".json":
        p = p.with_suffix(".safetensors")
    cfg_path = p.with_suffix(".json")
    if not p.is_file():
        raise ValueError(f"{p}: no {what} checkpoint ({hint})")
    if not cfg_path.is_file():
        raise ValueError(f"{cfg_path}: {what} config missing beside the checkpoint ({hint})")
    try:
        config = json.loads(cfg_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{cfg_path}: corrupt {what} config ({str(e).splitlines()[0]})") from None
    if not isinstance(config, dict) or config.get("format") != fmt:
        found = config.get("format") if isinstance(config, dict) else None
        article = "an" if what[:1].lower() in "aeiou" else "a"
        raise ValueError(f"{cfg_path}: not {article} {what} config (format {found!r}, expected {fmt!r})")
    if config.get("sha256") and config["sha256"] != sha256_file(p):
        raise ValueError(f"{p}: corrupt {what} checkpoint (its SHA-256 does not match the config)")
    try:
        from safetensors.torch import load_file

        tensors = load_file(str(p))
    except Exception as e:  # safetensors raises several types for damaged files
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ValueError(f"{p}: corrupt {what} checkpoint ({msg})") from None
    return tensors, config

