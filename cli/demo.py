"""`physmodpo demo`: the main job until the training loop lands.

Checks the embedded motion capture and the SMPL body in both simulators, and
renders a real clip so that there is something to look at.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import CLIError, domain_errors


@domain_errors
def demo(
    spec: Annotated[Path, typer.Option("--spec", help="Spec naming the embodiment and data split.")] = Path(
        "configs/demo.yaml"),
    out: Annotated[Path, typer.Option("--out", help="Output directory (report.json and the video).")] = Path(
        "runs/demo"),
    clips: Annotated[int, typer.Option(help="Real clips replayed in MuJoCo (0 = the spec's n_prompts).")] = 0,
    seconds: Annotated[float, typer.Option(help="Simulated seconds of the unactuated drop.")] = 3.0,
    video: Annotated[Optional[str], typer.Option(help="Video file name under --out (.gif or .mp4); '' for none.")] =
    "clip.gif",
    tracker: Annotated[str, typer.Option(help="Tracker that realises the clips in simulation; '' for none.")] =
    "mujoco-wbc",
) -> None:
    """Summarise the embedded data, check the body in MuJoCo and PyBullet, track real clips, render one."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from tqdm import tqdm

    from physmodpo_core.data.dataset import dataset_info, default_dataset_path, load_default, load_motions
    from physmodpo_core.diagnostics import fk_error, passive_drop
    from physmodpo_core.spec import load_spec, resolve_spec

    if seconds <= 0 or clips < 0:
        raise CLIError("--seconds must be positive and --clips non-negative")
    if video and Path(video).suffix.lower() not in (".gif", ".mp4"):
        raise CLIError(f"{video}: video must end in .gif or .mp4")
    resolved = resolve_spec(load_spec(spec))
    if "embodiment" not in resolved.plugins:
        raise CLIError(f"{spec}: the demo needs an embodiment slot")
    emb = resolved.build("embodiment")
    settings = resolved.spec.data
    path = default_dataset_path() if settings.dataset == "default" else Path(settings.dataset)

    info = dataset_info(path)
    typer.echo(f"data set {path.name}: {info['clips']} clips, {info['frames']} frames, {info['hours']:.2f} h")
    typer.echo("  " + ", ".join(f"{k}={v}" for k, v in sorted(info["per_split"].items())))
    typer.echo("  contents: " + ", ".join(f"{k} {v}" for k, v in sorted(info["per_content"].items())))

    motions = load_default(split=settings.split) if settings.dataset == "default" else [
        m for m in load_motions(path) if m.meta.get("split") == settings.split]
    n = clips or settings.n_prompts or 4
    picked = sorted(motions, key=lambda m: m.name)[:: max(1, len(motions) // n)][:n]
    if not picked:
        raise CLIError(f"{path}: no clips in split {settings.split!r}")

    typer.echo(f"\nembodiment {emb.name}: {emb.total_mass:.1f} kg, {len(emb.joint_names)} actuated DoF")
    rows = []
    for m in tqdm(picked, desc="kinematic replay in MuJoCo", unit="clip", leave=False):
        m = emb.retarget(m)
        err = fk_error(emb, [m])
        limit = getattr(emb, "limit_violation", None)
        outside = float((limit(emb.motion_to_qpos(m)) > 0).any(axis=1).mean()) if limit else float("nan")
        rows.append({"clip": m.name, "frames": m.n_frames, "fk_error_mm": 1000 * err,
                     "frames_outside_limits": outside, "caption": (m.meta.get("captions") or [""])[0]})
    typer.echo(f"{'clip':<42} {'frames':>6} {'FK vs MuJoCo mm':>16} {'frames past limits':>19}  caption")
    for r in rows:
        typer.echo(f"{r['clip'][:42]:<42} {r['frames']:>6} {r['fk_error_mm']:>16.4f} "
                   f"{100 * r['frames_outside_limits']:>18.1f}%  {r['caption']}")

    drops = []
    for sim in tqdm(("mujoco", "pybullet"), desc="unactuated drop", leave=False):
        drops.append(passive_drop(emb, sim, seconds))
    typer.echo(f"\nunactuated drop, {seconds:g} s simulated, zero torque:")
    typer.echo(f"{'simulator':<10} {'finite':>6} {'pelvis m':>9} {'speed m/s':>10} {'settled s':>10} "
               f"{'lowest mm':>10} {'wall s':>7}")
    for d in drops:
        typer.echo(f"{d.simulator:<10} {str(d.finite):>6} {d.root_height:>9.3f} {d.max_speed:>10.3f} "
                   f"{d.settle_time:>10.2f} {1000 * d.lowest:>10.1f} {d.wall_seconds:>7.2f}")

    tracked = []
    if tracker:
        from physmodpo_core.registry import get_registry

        trk = get_registry().create("tracker", tracker, {})
        for m in tqdm(picked, desc=f"tracking with {tracker}", unit="clip", leave=False):
            tracked.append(trk.track(emb.retarget(m), emb))
        typer.echo(f"\ntracking with {tracker} (reference state initialisation, joint torques only):")
        typer.echo(f"{'clip':<42} {'frames':>9} {'ok':>4} {'mean cm':>8} {'max cm':>7}  reason")
        for r in tracked:
            err = r.diagnostics["body_pos_error"]
            typer.echo(f"{r.reference.name[:42]:<42} {r.motion.n_frames:>4}/{r.reference.n_frames:<4} "
                       f"{'yes' if r.success else 'no':>4} {100 * err.mean():>8.1f} {100 * err.max():>7.1f}  "
                       f"{r.failure_reason}")

    out.mkdir(parents=True, exist_ok=True)
    video_path = None
    if video:
        from physmodpo_core.render import render_motions

        clip = picked[0]
        shown = [clip.slice(0, min(clip.n_frames, 150))]
        if tracked:  # reference and tracked side by side, as far as the tracker got
            n = min(tracked[0].motion.n_frames, 150)
            shown = [clip.slice(0, n), tracked[0].motion.slice(0, n)]
        video_path = render_motions(emb, shown, out / video, width=480, height=300)
        what = "reference (left) and tracked (right)" if tracked else "the reference"
        typer.echo(f"\nrendered {what} of {clip.name} ({clip.meta.get('captions', [''])[0]}) to {video_path}")
    report = {"spec": str(spec), "dataset": info, "embodiment": {"name": emb.name, "mass_kg": emb.total_mass},
              "replay": rows, "drop": [d.__dict__ for d in drops],
              "tracking": [{"clip": r.reference.name, "success": r.success, "reason": r.failure_reason,
                            "frames": r.motion.n_frames, "mean_error_m": float(r.diagnostics["body_pos_error"].mean())}
                           for r in tracked],
              "video": str(video_path) if video_path else None}
    tmp = out / ".report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1, default=float))
    tmp.replace(out / "report.json")
    typer.echo(f"wrote {out / 'report.json'}")
    if not all(d.finite for d in drops) or any(r["fk_error_mm"] > 1.0 for r in rows):
        raise typer.Exit(1)
