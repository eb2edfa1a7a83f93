"""``physmodpo train evaluator``: train the TMR-style text-motion evaluators.

``--role reward`` trains the evaluator behind the ``m2t`` reward, ``--role judge``
the independent one used only for reported metrics, ``--role both`` the two
one after the other (the judge with seed + 1, so the two never share a seed).
Each checkpoint (``evaluator-<role>.safetensors`` + ``.json``) is written
atomically to ``--out``; a table of the test-split retrieval figures follows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import CLIError, domain_errors

_COLUMNS = ("role", "arch", "steps", "seconds", "R@1", "R@2", "R@3", "mm_dist", "m2t_own", "m2t_shuffled")


def _table(rows: list[dict]) -> str:
    cells = [list(_COLUMNS)] + [[str(r.get(c, "")) for c in _COLUMNS] for r in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(_COLUMNS))]
    lines = ["  ".join(v.ljust(w) for v, w in zip(row, widths)) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


@domain_errors
def evaluator(
    role: str = typer.Option("both", "--role", help="reward, judge or both."),
    out: Path = typer.Option(Path("data/models"), "--out", help="Folder for evaluator-<role>.safetensors/.json."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Optimiser steps (default: reward 400, judge 1500)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed (default: reward 0, judge 1; both: judge = seed+1)."),
    batch_size: int = typer.Option(64, "--batch-size", help="Clips per step."),
    threshold: float = typer.Option(0.8, "--negative-threshold",
                                    help="MiniLM caption cosine above which pairs are not negatives."),
    threads: int = typer.Option(1, "--threads", help="Torch threads."),
    tiny: bool = typer.Option(False, "--tiny", help="A very small model (smoke test)."),
    progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
) -> None:
    """Train the reward and/or judge text-motion evaluator on the embedded train split."""
    from physmodpo_core.evaluator import DEFAULTS, ROLES, train_evaluator

    if role not in ROLES + ("both",):
        raise CLIError(f"unknown role {role!r} (choose reward, judge or both)")
    if steps is not None and steps < 1:
        raise CLIError(f"--steps must be >= 1, got {steps}")
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: not a folder")
    roles = list(ROLES) if role == "both" else [role]
    rows = []
    for r in roles:
        s = seed if seed is None or r == "reward" or role != "both" else seed + 1
        res = train_evaluator(r, out, steps=steps, seed=s, batch_size=batch_size, negative_threshold=threshold,
                              tiny=tiny, progress=progress, threads=threads)
        rows.append({"role": r, "arch": DEFAULTS[r]["arch"], "steps": res["steps"], "seconds": res["seconds"],
                     **res["test"]})
        typer.echo(f"wrote {res['path']}", err=True)
    typer.echo("test split (44 clips, first caption each; R@k text-to-motion in batches of 32 distinct captions)")
    typer.echo(_table(rows))
