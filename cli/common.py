"""Shared CLI helpers: one-line domain errors with exit code 2."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import typer

#: Exit code for bad input (malformed files, unknown plugins, invalid values).
EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """Raised by command code for a user-facing one-line error."""


def fail(message: str, code: int = EXIT_BAD_INPUT) -> "typer.Exit":
    """Print ``error: message`` on stderr and return the Exit to raise."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def domain_errors(fn):
    """Turn the project's domain exceptions into a one-line message and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from physmodpo_core.params import SpecError
        from physmodpo_core.types import MotionError

        try:
            return fn(*args, **kwargs)
        except (CLIError, SpecError, MotionError, FileNotFoundError, ValueError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise fail(msg) from None
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            sys.exit(130)

    return wrapper


def first_line(e: Exception) -> str:
    """The first line of an exception's message (its type's name where it has none)."""
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def load_motion_inputs(inputs: list[str], split: str | None, bvh_map: str = "bandai") -> list:
    """Motions from dataset files, BVH files (fitted to SMPL with the joint map ``bvh_map``) and
    ``default``, in input order; a bad input is a :class:`CLIError`."""
    from physmodpo_core.data.dataset import load_default, load_motions

    if not inputs:
        raise CLIError("no inputs: give motion files (.npz, .bvh) or 'default'")
    groups: list[list] = []
    bvh: list[tuple[int, dict]] = []
    for item in inputs:
        if item == "default":
            groups.append(load_default(split=split))
            continue
        path = Path(item)
        if not path.is_file():
            raise CLIError(f"{item}: no such file")
        suffix = path.suffix.lower()
        if suffix == ".npz":
            try:
                groups.append(load_motions(path, split=split))
            except (OSError, KeyError, ValueError) as e:
                raise CLIError(f"{item}: cannot read motions ({first_line(e)})") from None
        elif suffix == ".bvh":
            from physmodpo_core.data.joint_maps import bvh_targets

            try:
                clip = bvh_targets(path, bvh_map)
            except (OSError, KeyError, ValueError, IndexError) as e:
                raise CLIError(f"{item}: cannot read BVH ({first_line(e)})") from None
            bvh.append((len(groups), clip))
            groups.append([])
        else:
            raise CLIError(f"{item}: not a motion file (.npz dataset or .bvh)")
    if bvh:
        from physmodpo_core.data.retarget import retarget_many

        fitted = retarget_many([c for _, c in bvh])
        for (g, _), (motion, _report) in zip(bvh, fitted):
            groups[g].append(motion)
    return [m for g in groups for m in g]
