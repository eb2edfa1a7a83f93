"""The run directory: one place where every artifact of a run is written, atomically.

A run directory holds the resolved spec (``spec.json``), the prompts, and one
folder per round (samples, tracks, scores, pairs, the trained checkpoint and its
history) plus the evaluation. Every file goes through :class:`RunStore`, which
writes a temporary file beside the target and renames it, so an interrupted run
never leaves half a file: a stage whose output file exists is finished, and a
resumed run skips it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .types import Motion

__all__ = ["RunStore", "RunMismatch", "atomic_write_text"]


class RunMismatch(ValueError):
    """The run directory was made by a different spec."""


def atomic_write_text(path: Path, text: str) -> Path:
    from .npzio import atomic_write

    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not np.isfinite(v):
        return None if np.isnan(v) else (1e308 if v > 0 else -1e308)
    return v


class RunStore:
    """Atomic reads and writes under one run directory."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)

    def path(self, *parts: str) -> Path:
        return self.root.joinpath(*parts)

    def exists(self, *parts: str) -> bool:
        return self.path(*parts).exists()

    # ------------------------------------------------------------------ json
    def write_json(self, rel: str, obj: Any) -> Path:
        return atomic_write_text(self.path(rel), json.dumps(_plain(obj), indent=1, sort_keys=False) + "\n")

    def read_json(self, rel: str) -> Any:
        p = self.path(rel)
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{p}: damaged JSON ({e.msg} at line {e.lineno}); delete it to redo that stage") from None

    def write_text(self, rel: str, text: str) -> Path:
        return atomic_write_text(self.path(rel), text)

    # ------------------------------------------------------------------ motions
    def write_motions(self, rel: str, motions: Sequence[Motion], info: dict | None = None) -> Path:
        from .data.dataset import save_motions

        p = self.path(rel)
        p.parent.mkdir(parents=True, exist_ok=True)
        save_motions(p, motions, info=info, allow_float16=False)  # exact: pairs are trained on these
        return p

    def read_motions(self, rel: str) -> list[Motion]:
        from .data.dataset import load_motions

        return load_motions(self.path(rel))

    # ------------------------------------------------------------------ spec
    def bind_spec(self, spec_dict: dict, *, force: bool = False) -> None:
        """Record the resolved spec; refuse a directory that holds another spec's run."""
        key = "spec.json"
        mine = _plain(_comparable(spec_dict))
        if self.exists(key) and not force:
            theirs = _comparable(self.read_json(key))
            if theirs != mine:
                diff = sorted(k for k in set(theirs) | set(mine) if theirs.get(k) != mine.get(k))
                raise RunMismatch(f"{self.root}: holds a run of a different spec (differs in {', '.join(diff)}); "
                                  "use another --out, or --restart to start over")
        self.root.mkdir(parents=True, exist_ok=True)
        self.write_json(key, spec_dict)


def _settings_defaults() -> dict:
    import dataclasses

    from .spec import _SETTINGS

    return {name: {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
            for name, cls in _SETTINGS.items()}


def _comparable(d: dict) -> dict:
    """The parts of a resolved spec that change results (not descriptions or plugin versions).

    A settings section is completed with the current defaults first, so a run recorded before a
    setting existed still matches a spec that leaves it at its default (the default keeps the old
    behaviour)."""
    out = {}
    defaults = _settings_defaults()
    for k, v in d.items():
        if k in ("description",):
            continue
        if k in defaults and isinstance(v, dict):
            v = {**_plain(defaults[k]), **v}
        if isinstance(v, dict) and "params" in v:
            v = {"name": v.get("name"), "params": v.get("params")}
        elif isinstance(v, list):
            v = [{"name": x.get("name"), "params": x.get("params")} if isinstance(x, dict) else x for x in v]
        out[k] = v
    return _plain(out)
