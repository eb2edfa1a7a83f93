"""``physmodpo data``: import motion files to SMPL, inspect datasets, rebuild the default set.

Every bad input is one ``error: <file>: <what>`` line on stderr with exit code 2,
and no output file is left behind (everything is written to temporary files
and renamed only after the whole import succeeded).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from physmodpo_cli.common import CLIError, domain_errors

app = typer.Typer(help="Import motion data (BVH, DeepMimic, AMASS) to SMPL and inspect datasets.",
                  no_args_is_help=True)
import_app = typer.Typer(help="Import motion files, retargeted to SMPL at 30 fps.", no_args_is_help=True)
app.add_typer(import_app, name="import")


def _table(reports) -> None:
    typer.echo(f"{'clip':<44} {'frames':>7} {'seconds':>8} {'mean err cm':>12} {'max err cm':>11} {'dir err deg':>12}")
    for r in reports:
        typer.echo(f"{r['name'][:44]:<44} {r['frames']:>7d} {r['seconds']:>8.2f} "
                   f"{100 * r['mean_error_m']:>12.2f} {100 * r['max_error_m']:>11.2f} "
                   f"{r.get('direction_error_deg', 0.0):>12.1f}")
    if reports:
        mean = sum(r["mean_error_m"] for r in reports) / len(reports)
        typer.echo(f"{len(reports)} clips, {sum(r['frames'] for r in reports)} frames, mean error {100 * mean:.2f} cm")


def _write_outputs(out: Path, motions, reports: list[dict], info: dict) -> None:
    """DIR/motions.npz and DIR/report.json, both or neither."""
    from physmodpo_core.data.dataset import save_motions

    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=".import-", dir=out))
    try:
        save_motions(tmp_dir / "motions.npz", motions, info)
        (tmp_dir / "report.json").write_text(json.dumps({"clips": reports, **info}, indent=1))
        os.replace(tmp_dir / "motions.npz", out / "motions.npz")
        os.replace(tmp_dir / "report.json", out / "report.json")
    finally:
        for f in tmp_dir.glob("*"):
            f.unlink()
        tmp_dir.rmdir()


def _finish(out: Path, results, source: str) -> None:
    motions = [m for m, _ in results]
    reports = [r.as_dict() if hasattr(r, "as_dict") else r for _, r in results]
    _write_outputs(out, motions, reports, {"source": source})
    _table(reports)
    typer.echo(f"wrote {out / 'motions.npz'} and {out / 'report.json'}")


@import_app.command("bvh")
@domain_errors
def import_bvh(
    paths: Annotated[List[Path], typer.Argument(help="BVH files.")],
    skeleton: Annotated[str, typer.Option("--skeleton", help="Joint map: bandai, cmu or MAP.yaml.")] = "bandai",
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("out"),
    iters: Annotated[int, typer.Option(help="L-BFGS iterations of the SMPL fit.")] = 150,
) -> None:
    """Import BVH files (any hierarchy) through a joint map; writes DIR/motions.npz + DIR/report.json."""
    from physmodpo_core.data.joint_maps import bvh_targets, get_joint_map
    from physmodpo_core.data.retarget import retarget_many

    jmap = get_joint_map(skeleton)
    clips = [bvh_targets(p, jmap) for p in paths]  # parse everything before fitting anything
    names = [c["name"] for c in clips]
    if len(set(names)) != len(names):
        raise CLIError(f"{paths[0]}: two input files share the clip name {sorted(names)[0]!r}")
    results = [r for c in clips for r in retarget_many([c], iters=iters)]
    _finish(out, results, f"bvh ({jmap.name})")


@import_app.command("deepmimic")
@domain_errors
def import_deepmimic_cmd(
    paths: Annotated[Optional[List[Path]], typer.Argument(help="humanoid3d_*.txt clips (default: all PyBullet ships).")] = None,
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("out"),
    iters: Annotated[int, typer.Option(help="L-BFGS iterations of the SMPL fit.")] = 150,
) -> None:
    """Import DeepMimic humanoid3d clips (default: every clip pybullet_data ships)."""
    from physmodpo_core.data.deepmimic import import_deepmimic

    _finish(out, import_deepmimic(paths or None, iters=iters), "deepmimic")


@import_app.command("amass")
@domain_errors
def import_amass_cmd(
    paths: Annotated[List[Path], typer.Argument(help="AMASS-style .npz files.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("out"),
    up: Annotated[str, typer.Option(help="World up axis of the files: z (AMASS) or y.")] = "z",
) -> None:
    """Import AMASS-style npz files (poses, trans, mocap_framerate)."""
    from physmodpo_core.data.amass import read_amass

    results = []
    for p in paths:
        m = read_amass(p, up=up)
        results.append((m, {"name": m.name, "frames": m.n_frames, "seconds": m.duration,
                            "mean_error_m": 0.0, "max_error_m": 0.0}))
    _finish(out, results, "amass")


@app.command("info")
@domain_errors
def info(
    path: Annotated[Optional[Path], typer.Argument(help="A dataset .npz (default: the embedded one).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Counts per content label and split, total hours."""
    from physmodpo_core.data.dataset import dataset_info, default_dataset_path

    p = path or default_dataset_path()
    if path is None and not p.exists():
        raise CLIError(f"{p}: the embedded dataset is missing; run `physmodpo data build-default`")
    d = dataset_info(p)
    if as_json:
        typer.echo(json.dumps(d, indent=1))
        return
    typer.echo(f"{d['path']}: {d['clips']} clips, {d['frames']} frames at {d['fps']:g} fps, {d['hours']:.3f} h")
    typer.echo("splits: " + ", ".join(f"{k} {v}" for k, v in d["per_split"].items()))
    typer.echo(f"{'content':<24} {'clips':>6}")
    for k, v in d["per_content"].items():
        typer.echo(f"{k:<24} {v:>6}")


@app.command("build-default")
@domain_errors
def build_default_cmd(
    source: Annotated[Path, typer.Option("--source", help="Folder with bandai-namco-1/2 or dataset-1/2.tar.xz.")] = Path("../shared/data/bandai-namco"),
    out: Annotated[Path, typer.Option("--out", help="Output .npz.")] = Path("data/bandai_namco_default.npz"),
    per_combo: Annotated[int, typer.Option(help="dataset-2 clips per content x style.")] = 3,
    seed: Annotated[int, typer.Option(help="Selection / caption / split seed.")] = 0,
    iters: Annotated[int, typer.Option(help="L-BFGS iterations of the SMPL fit.")] = 150,
) -> None:
    """Rebuild the embedded default dataset from the Bandai-Namco archives."""
    from tqdm import tqdm

    from physmodpo_core.data.bandai import build_default
    from physmodpo_core.data.dataset import dataset_info

    if not source.exists():
        raise CLIError(f"{source}: no such directory")
    info_ = build_default(source, out, per_combo=per_combo, seed=seed, iters=iters, progress=tqdm)
    d = dataset_info(out)
    typer.echo(f"wrote {out}: {d['clips']} clips, {d['frames']} frames, {d['hours']:.3f} h, "
               f"{out.stat().st_size / 1e6:.1f} MB, mean fit error {100 * info_['fit_error_mean_m']:.2f} cm, "
               f"rotations {info_['rotation_dtype']} (quantisation error {1000 * info_['quantization_error_m']:.3f} mm), "
               f"{info_['build_seconds']:.0f} s")
    typer.echo("splits: " + ", ".join(f"{k} {v}" for k, v in d["per_split"].items()))
