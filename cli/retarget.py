"""``physmodpo retarget``: SMPL motions -> Unitree G1 / H1 joint trajectories (CSV and/or npz).

Inputs are physmodpo motion datasets (``.npz`` written by ``physmodpo data``), BVH files
(fitted to SMPL first, with the joint map ``--bvh-map``, as ``physmodpo track`` does) or
``default`` for the embedded set (``--split``, ``--limit`` select clips).
Each clip is retargeted by keypoint IK (:mod:`physmodpo_plugins.embodiments.retarget_ik`)
and written to ``OUT/<clip>.csv`` / ``OUT/<clip>.npz`` atomically. A table
reports frames, mean keypoint error (cm), joint-limit hits and seconds per clip.
Bad input: one ``error: ...`` line and exit code 2.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from physmodpo_cli.common import CLIError, domain_errors, load_motion_inputs

ROBOTS = ("unitree-g1", "unitree-h1")
FORMATS = ("csv", "npz", "both")


def _safe_name(name: str, k: int) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")
    return s or f"clip_{k:04d}"


@domain_errors
def retarget(
    inputs: Annotated[List[str], typer.Argument(help="Motion datasets (.npz), BVH files, or 'default' for the embedded set.")],
    robot: Annotated[str, typer.Option("--robot", help="unitree-g1 or unitree-h1.")] = "unitree-g1",
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("retargeted"),
    fmt: Annotated[str, typer.Option("--format", help="csv, npz or both.")] = "both",
    split: Annotated[Optional[str], typer.Option("--split", help="Only clips of this split.")] = None,
    limit: Annotated[Optional[int], typer.Option("--limit", help="At most this many clips.")] = None,
    bvh_map: Annotated[str, typer.Option("--bvh-map", help="Joint map for BVH inputs (bandai, cmu, MAP.yaml).")] = "bandai",
) -> None:
    """Retarget SMPL motions to a Unitree robot and write Unitree-style CSV / npz files."""
    if robot not in ROBOTS:
        raise CLIError(f"unknown robot {robot!r}; choose one of {', '.join(ROBOTS)}")
    if fmt not in FORMATS:
        raise CLIError(f"unknown format {fmt!r}; choose csv, npz or both")
    if limit is not None and limit <= 0:
        raise CLIError(f"--limit must be positive, got {limit}")
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: exists and is not a directory")
    motions = load_motion_inputs(list(inputs), split, bvh_map)
    if limit is not None:
        motions = motions[:limit]
    if not motions:
        raise CLIError("no motions to retarget" + (f" (split {split!r})" if split else ""))

    from physmodpo_plugins.embodiments.retarget_ik import write_csv, write_npz
    from physmodpo_plugins.embodiments.unitree import UnitreeG1, UnitreeH1

    emb = UnitreeG1() if robot == "unitree-g1" else UnitreeH1()
    out.mkdir(parents=True, exist_ok=True)
    typer.echo(f"{'clip':<44} {'frames':>7} {'kp err cm':>10} {'limit hits':>11} {'seconds':>8}")
    used: set[str] = set()
    total_err, total_frames = 0.0, 0
    for k, m in enumerate(motions):
        r = emb.retarget(m)
        base = _safe_name(m.name, k)
        while base in used:
            base = f"{base}_{k}"
        used.add(base)
        if fmt in ("csv", "both"):
            write_csv(str(out / f"{base}.csv"), r)
        if fmt in ("npz", "both"):
            write_npz(str(out / f"{base}.npz"), r, joint_names=emb.joint_names)
        meta = r.meta
        typer.echo(f"{base[:44]:<44} {r.n_frames:>7d} {100 * meta['retarget_error_m']:>10.2f} "
                   f"{meta['joint_limit_hits']:>11d} {meta['retarget_seconds']:>8.2f}")
        total_err += meta["retarget_error_m"]
        total_frames += r.n_frames
    typer.echo(f"{len(motions)} clips, {total_frames} frames, mean keypoint error "
               f"{100 * total_err / len(motions):.2f} cm -> {out}")
