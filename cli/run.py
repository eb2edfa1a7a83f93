"""``physmodpo run``, ``physmodpo evaluate`` and ``physmodpo ablate``: the PhysMoDPO loop from a spec.

``run SPEC`` runs every round (sample K per prompt, track, score, select pairs, train
PhysMoDPO and the SFT baseline on the same pairs), then the evaluation after tracking,
and prints the results table. All artifacts go to ``--out`` (default ``runs/<spec name>``);
running the same command again resumes: finished stages are read back, not redone.

``evaluate RUN_DIR`` (re)computes the table of a run directory.

``ablate SPEC --swap tracker=mujoco-wbc,pybullet-wbc`` runs the spec once per value (several
``--swap`` options give every combination), each in its own sub-directory with the same
seeds and prompts, and prints one comparison table. A swap key is a slot (``tracker``,
``selector``), a setting (``training.beta``), a param (``tracker.params.kp``) or ``rewards``
(a ``+``-joined list of reward names, e.g. ``rewards=track+slide,track+slide+m2t``).
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from .common import CLIError, domain_errors


def _resolve(spec_path: Path, overrides: dict | None = None):
    from physmodpo_core.spec import load_spec, parse_spec, resolve_spec, spec_with_overrides

    spec = load_spec(spec_path)
    if overrides:
        raw = spec_with_overrides(spec.raw, overrides)
        spec = parse_spec(raw, str(spec_path))
    return resolve_spec(spec)


def _finish(run, videos: Optional[int]) -> dict:
    from physmodpo_core.evaluate_run import evaluate_run, format_table

    rows = evaluate_run(run, videos=videos)
    typer.echo(format_table(rows))
    typer.echo(f"\nrun directory: {run.store.root}  (table: eval/table.md, plots: eval/plots/, videos: eval/videos/)")
    return rows


@domain_errors
def run(
    spec: Annotated[Path, typer.Argument(help="YAML spec (see configs/).")],
    out: Annotated[Optional[Path], typer.Option("--out", help="Run directory (default runs/<spec name>).")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Tracking worker processes.")] = 1,
    restart: Annotated[bool, typer.Option("--restart", help="Delete the run directory and start over.")] = False,
    evaluate: Annotated[bool, typer.Option("--evaluate/--no-evaluate", help="Evaluate after the rounds.")] = True,
    videos: Annotated[Optional[int], typer.Option("--videos", min=0, help="Videos to render (default: the spec's).")] = None,
) -> None:
    """Run the PhysMoDPO rounds of SPEC, then the evaluation after tracking; resumes a stopped run."""
    from physmodpo_core.loop import run_loop

    resolved = _resolve(spec)
    out = out or Path("runs") / resolved.spec.name
    r = run_loop(resolved, out, workers=workers, restart=restart)
    if evaluate:
        _finish(r, videos)


@domain_errors
def evaluate_cmd(
    run_dir: Annotated[Path, typer.Argument(help="A run directory made by physmodpo run.")],
    workers: Annotated[int, typer.Option("--workers", min=1, help="Tracking worker processes.")] = 1,
    videos: Annotated[Optional[int], typer.Option("--videos", min=0, help="Videos to render (default: the spec's).")] = None,
) -> None:
    """Evaluate a run directory after tracking and print the table."""
    from physmodpo_core.loop import Run
    from physmodpo_core.spec import parse_spec, resolve_spec
    from physmodpo_core.store import RunStore

    store = RunStore(run_dir)
    if not store.exists("spec.json"):
        raise CLIError(f"{run_dir}: not a run directory (no spec.json)")
    d = store.read_json("spec.json")
    raw = {k: v for k, v in d.items()}
    for key, v in list(raw.items()):
        if isinstance(v, dict) and "params" in v and "name" in v:
            raw[key] = {"name": v["name"], "params": v["params"]}
        elif key == "rewards":
            raw[key] = [{"name": x["name"], "params": x["params"]} for x in v]
    resolved = resolve_spec(parse_spec(raw, str(store.path("spec.json"))))
    _finish(Run(resolved, store, workers=workers), videos)


def _parse_swaps(swaps: list[str]) -> list[tuple[str, list]]:
    import yaml

    out = []
    for s in swaps:
        if "=" not in s:
            raise CLIError(f"--swap {s!r}: expected KEY=VALUE1,VALUE2")
        key, vals = s.split("=", 1)
        key = key.strip()
        values = [v.strip() for v in vals.split(",") if v.strip()]
        if not key or not values:
            raise CLIError(f"--swap {s!r}: expected KEY=VALUE1,VALUE2")
        parsed = []
        for v in values:
            if key == "rewards":
                parsed.append([{"name": n} for n in v.split("+") if n])
            else:
                parsed.append(yaml.safe_load(v))
        out.append((key, parsed))
    return out


def _spec_swaps(ablation: dict) -> list[tuple[str, list]]:
    out = []
    for key, values in ablation.items():
        if key == "rewards":
            vals = []
            for v in values:
                names = v.split("+") if isinstance(v, str) else list(v)
                vals.append([{"name": n} if isinstance(n, str) else n for n in names])
            out.append((key, vals))
        else:
            out.append((str(key), list(values)))
    return out


#: training settings that change nothing before the first optimiser step
_TRAIN_ONLY = {"beta", "lambda_sft", "dpo_weight", "lr", "weight_decay", "batch_size", "steps", "warmup_steps",
               "grad_clip", "train_params"}


def _share_unchanged(src: Path, dst: Path, keys: set[str]) -> None:
    """Hard-link into ``dst`` the stages of ``src`` that the swapped ``keys`` cannot change.

    Variants of an ablation share seeds and prompts, so stages upstream of every swapped key
    are identical: the first round's samples and tracks when only training settings, the
    selector or the rewards change (its scores too when the rewards do not change), and the
    evaluation rows that involve no fine-tuned model (real clips, the physics-only baseline,
    the base generator) whenever the tracker, generator, data and evaluation stay the same.
    """
    import os

    def train_only(k: str) -> bool:
        return k.startswith("training.") and k.split(".", 1)[1] in _TRAIN_ONLY

    upstream_same = all(train_only(k) or k in ("selector", "rewards") or k.startswith(("selector.", "rewards"))
                        for k in keys)
    if not upstream_same or not src.exists():
        return
    rel = ["round-1/samples.npz", "round-1/tracks", "eval/real", "eval/baseline", "eval/base"]
    if not any(k == "rewards" or k.startswith("rewards") for k in keys):
        rel.append("round-1/scores.json")
    for r in rel:
        s = src / r
        if not s.exists():
            continue
        files = [s] if s.is_file() else [p for p in s.rglob("*") if p.is_file()]
        for f in files:
            d = dst / f.relative_to(src)
            if d.exists():
                continue
            d.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(f, d)
            except OSError:
                import shutil

                shutil.copy2(f, d)


def _slug(overrides: dict) -> str:
    parts = []
    for k, v in overrides.items():
        if isinstance(v, list):
            v = "+".join(x["name"] for x in v)
        if isinstance(v, dict):
            v = v.get("name", "custom")
        parts.append(f"{k.split('.')[-1]}={v}")
    return "_".join(parts).replace("/", "-")


@domain_errors
def ablate(
    spec: Annotated[Path, typer.Argument(help="YAML spec to vary.")],
    swap: Annotated[Optional[List[str]], typer.Option("--swap", help="KEY=V1,V2 (repeatable; every combination "
                                                      "runs). Default: the spec's ablation section.")] = None,
    out: Annotated[Optional[Path], typer.Option("--out", help="Directory (default runs/ablate-<spec name>).")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Tracking worker processes.")] = 1,
    videos: Annotated[int, typer.Option("--videos", min=0, help="Videos per variant.")] = 0,
) -> None:
    """Run SPEC once per variant (same seeds and prompts) and print one comparison table."""
    from physmodpo_core.evaluate_run import evaluate_run, format_table
    from physmodpo_core.loop import run_loop

    base = _resolve(spec)
    swaps = _parse_swaps(swap) if swap else _spec_swaps(base.spec.ablation)
    if not swaps:
        raise CLIError(f"{spec}: nothing to vary: give --swap KEY=V1,V2 or an ablation section in the spec")
    out = out or Path("runs") / f"ablate-{base.spec.name}"
    variants = []
    for combo in itertools.product(*[vals for _, vals in swaps]):
        overrides = {k: v for (k, _), v in zip(swaps, combo)}
        variants.append((overrides, _resolve(spec, overrides)))  # every variant is checked before any runs
    table: dict[str, dict] = {}
    first = None
    for overrides, resolved in variants:
        name = _slug(overrides)
        typer.echo(f"== variant {name}", err=True)
        if first is not None:
            _share_unchanged(out / first, out / name, set(overrides))
        first = first or name
        r = run_loop(resolved, out / name, workers=workers)
        rows = evaluate_run(r, videos=videos)
        last = f"physmodpo-r{resolved.spec.training.rounds}"
        if "base" in rows and "base" not in table:
            table["base"] = rows["base"]
        table[name] = rows.get(last) or rows.get("base", {})
    from physmodpo_core.store import RunStore

    text = format_table(table)
    RunStore(out).write_text("ablation.md", text + "\n")
    RunStore(out).write_json("ablation.json", table)
    typer.echo(text)
