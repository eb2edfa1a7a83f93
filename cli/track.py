"""``physmodpo track`` and ``physmodpo render``: realise motions in physics, and look at the result.

``track`` reads motions (physmodpo motion datasets ``.npz``, BVH files through a joint map
and the SMPL fit, or ``default`` for the embedded set), retargets them to the embodiment,
tracks each with the tracker over ``--workers`` processes and writes, under ``--out``:
``<index>_<clip>.npz`` per clip (:mod:`physmodpo_core.trackio`; clips whose file exists
are not run again), ``summary.json``, and with ``--video N`` the first N results rendered
reference-beside-tracked in ``videos/``. A table lists clip, frames, success, reason,
mean / max body position error (cm) and wall seconds. The tracker and the body come from
``--tracker`` / ``--embodiment`` or a ``--spec`` (the flags replace its plugins and keep its
params; ``--set`` / ``--emb-set`` assign params). ``--control`` gives each clip a
spatial-control condition at its own joint positions, which the masked ``*-hover`` trackers
follow (the table then also gives the control error).

``render`` turns a saved result (reference and tracked, side by side or overlaid) or a
clip of a motion file into an ``.mp4`` or ``.gif``.

Bad input: one ``error: ...`` line, exit code 2, nothing written.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from .common import CLIError, domain_errors, first_line as _first_line, load_motion_inputs

VIDEO_SUFFIXES = (".mp4", ".gif")


def _assignments(items: list[str], option: str) -> dict:
    """``key=value`` options as a params mapping (each value read as YAML: numbers, booleans, lists)."""
    import yaml

    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise CLIError(f"{option} expects key=value, got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(value) if value.strip() else ""
        except yaml.YAMLError:
            raise CLIError(f"{option} {item!r}: the value is not valid YAML") from None
    return out


def _plugins(tracker: Optional[str], embodiment: Optional[str], spec: Optional[Path],
             tracker_sets: dict | None = None, embodiment_sets: dict | None = None):
    """(tracker name, raw params, embodiment name, raw params): the caller's ``registry.create``
    validates them.

    A spec gives both plugins and the params written for them; ``--tracker`` or ``--embodiment``
    given beside it replaces the plugin and keeps those params (``--tracker pybullet-wbc`` on a
    ``mujoco-wbc`` spec swaps the simulator and nothing else), and ``--set`` / ``--emb-set``
    assignments go over them. Without a spec the defaults are ``mujoco-wbc`` on ``smpl``.
    """
    t_name, t_params, e_name, e_params = tracker or "mujoco-wbc", {}, embodiment or "smpl", {}
    if spec is not None:
        from physmodpo_core.spec import load_spec, resolve_spec

        parsed = load_spec(spec)
        resolve_spec(parsed)  # the spec itself must be valid
        if "tracker" not in parsed.slots:
            raise CLIError(f"{spec}: the spec has no tracker slot")
        t_name, t_params = tracker or parsed.slots["tracker"].name, dict(parsed.slots["tracker"].params)
        if "embodiment" in parsed.slots:
            e_name, e_params = embodiment or parsed.slots["embodiment"].name, dict(parsed.slots["embodiment"].params)
    t_params.update(tracker_sets or {})
    e_params.update(embodiment_sets or {})
    return t_name, t_params, e_name, e_params


def _control_joints(control: str, density: float, emb, e_name: str) -> tuple:
    """The SMPL joints ``--control`` names (() for ``cross``), checked against the body's keypoints."""
    from physmodpo_core.control import joint_indices
    from physmodpo_core.skeleton import SMPL_JOINTS

    cross = control.strip() == "cross"
    joints = () if cross else tuple(j.strip() for j in control.split(",") if j.strip())
    if not joints and not cross:
        raise CLIError("--control: give SMPL joint names (e.g. pelvis,left_wrist,right_wrist) or 'cross'")
    if not 0.0 < density <= 1.0:
        raise CLIError(f"--control-density must be in (0, 1], got {density}")
    try:
        joint_indices(joints)
    except ValueError as e:
        raise CLIError(f"--control: {e}") from None
    if tuple(emb.skeleton.joint_names) != SMPL_JOINTS:
        from physmodpo_core.control import CONTROL_JOINTS

        keypoints = getattr(emb, "keypoints", None) or {}
        if cross and not any(j in keypoints for j in CONTROL_JOINTS):
            raise CLIError(f"--control cross: {e_name} has a keypoint for none of {', '.join(CONTROL_JOINTS)}")
        for j in joints:
            if j not in keypoints:
                raise CLIError(f"--control: {e_name} has no keypoint for the SMPL joint {j!r}; "
                               f"it has {', '.join(keypoints)}")
    return joints


def _conditions(refs: list, emb, joints: tuple, density: float, seed: int) -> list:
    """One spatial-control condition per reference for ``--control``: the SMPL ``joints`` (() =
    cross: a random non-empty subset of OmniControl's six per clip), each at its own positions on
    ``density`` of the frames (drawn with the seed). On a robot the joints are its keypoints for
    those SMPL joints, at the retargeted reference's positions."""
    import numpy as np

    from physmodpo_core.control import CONTROL_JOINTS, sample_mask
    from physmodpo_core.skeleton import SMPL_JOINTS
    from physmodpo_core.types import Condition

    keypoints = getattr(emb, "keypoints", None) or {}
    out = []
    for i, ref in enumerate(refs):
        names = list(ref.skeleton.joint_names)
        smpl = tuple(names) == SMPL_JOINTS
        rng = np.random.default_rng([int(seed), i])
        chosen = joints
        if not chosen:  # cross: from OmniControl's six, those the body has
            pool = [j for j in CONTROL_JOINTS if smpl or keypoints.get(j) in names]
            chosen = tuple(sorted(rng.choice(pool, size=int(rng.integers(1, len(pool) + 1)), replace=False)))
        smpl_mask = sample_mask(ref.n_frames, rng, density=density, joints=chosen)
        if smpl:
            mask = smpl_mask
        else:
            mask = np.zeros((ref.n_frames, len(names)), dtype=bool)
            for j in np.nonzero(smpl_mask.any(0))[0]:
                mask[:, names.index(keypoints[SMPL_JOINTS[j]])] = smpl_mask[:, j]
        out.append(Condition(text=ref.name or f"clip {i}", n_frames=ref.n_frames, fps=ref.fps,
                             targets=ref.positions, mask=mask, id=ref.name or f"clip{i}"))
    return out


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    tmp.replace(path)


def _row(result, wall: float, condition=None) -> dict:
    import numpy as np

    err = np.asarray(result.diagnostics.get("body_pos_error", []), dtype=float)
    row = {"clip": result.reference.name, "frames": result.reference.n_frames,
           "tracked_frames": result.motion.n_frames, "success": bool(result.success),
           "reason": result.failure_reason, "failure_frame": int(result.failure_frame),
           "mean_body_error_cm": float(100 * err.mean()) if err.size else float("nan"),
           "max_body_error_cm": float(100 * err.max()) if err.size else float("nan"),
           "wall_seconds": float(wall)}
    if condition is not None:
        from physmodpo_core.control import control_error

        row["control_error_cm"] = 100 * control_error(result.motion, condition)
    return row


@domain_errors
def track(
    inputs: Annotated[List[str], typer.Argument(help="Motion datasets (.npz), BVH files, or 'default'.")],
    tracker: Annotated[Optional[str], typer.Option(
        "--tracker", help="Tracker plugin (default mujoco-wbc, or the spec's).")] = None,
    embodiment: Annotated[Optional[str], typer.Option(
        "--embodiment", help="Embodiment plugin (default smpl, or the spec's).")] = None,
    spec: Annotated[Optional[Path], typer.Option(
        "--spec", help="Take tracker and embodiment, with their params, from a spec (flags given beside it win).")] = None,
    sets: Annotated[Optional[List[str]], typer.Option(
        "--set", help="Tracker param key=value (repeatable), e.g. lookahead_samples=8.")] = None,
    emb_sets: Annotated[Optional[List[str]], typer.Option(
        "--emb-set", help="Embodiment param key=value (repeatable), e.g. torque_scale=2.")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Worker processes (1 = in this process).")] = 1,
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("runs/track"),
    split: Annotated[Optional[str], typer.Option("--split", help="Only clips of this split.")] = None,
    limit: Annotated[Optional[int], typer.Option("--limit", help="At most this many clips.")] = None,
    max_frames: Annotated[Optional[int], typer.Option("--max-frames", help="Cut clips to this many frames.")] = None,
    video: Annotated[int, typer.Option("--video", help="Render the first N results to OUT/videos/.")] = 0,
    control: Annotated[Optional[str], typer.Option(
        "--control", help="Spatial control: SMPL joints (e.g. pelvis,left_wrist,right_wrist) or 'cross', "
                          "each at the clip's own positions; what a *-hover tracker follows.")] = None,
    control_density: Annotated[float, typer.Option(
        "--control-density", help="Share of the frames each --control joint is controlled on.")] = 1.0,
    bvh_map: Annotated[str, typer.Option("--bvh-map", help="Joint map for BVH inputs (bandai, cmu, MAP.yaml).")] =
    "bandai",
    seed: Annotated[int, typer.Option("--seed", help="Tracker seed.")] = 0,
    resume: Annotated[bool, typer.Option("--resume/--no-resume", help="Keep results already in OUT.")] = True,
    progress: Annotated[bool, typer.Option("--progress/--no-progress", help="Show a progress bar.")] = True,
) -> None:
    """Track motions in physics; write per-clip results, summary.json and a table."""
    from physmodpo_core.executor import make_executor, result_filename, track_many, TrackTask
    from physmodpo_core.registry import get_registry

    if workers < 1:
        raise CLIError(f"--workers must be at least 1, got {workers}")
    if video < 0:
        raise CLIError(f"--video must be non-negative, got {video}")
    if limit is not None and limit <= 0:
        raise CLIError(f"--limit must be positive, got {limit}")
    if max_frames is not None and max_frames < 2:
        raise CLIError(f"--max-frames must be at least 2, got {max_frames}")
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: exists and is not a directory")
    t_name, t_params, e_name, e_params = _plugins(tracker, embodiment, spec, _assignments(sets or [], "--set"),
                                                  _assignments(emb_sets or [], "--emb-set"))
    reg = get_registry()
    where = str(spec) if spec is not None else "track"
    emb = reg.create("embodiment", e_name, e_params, where=where)
    tr = reg.create("tracker", t_name, t_params, where=where)  # params are checked before anything is written
    if getattr(getattr(tr, "params", None), "masked", False) and control is None:
        raise CLIError(f"{t_name} follows only controlled targets: give --control JOINTS "
                       f"(e.g. pelvis,left_wrist,right_wrist, or 'cross')")
    control_joints = _control_joints(control, control_density, emb, e_name) if control is not None else None
    motions = load_motion_inputs(list(inputs), split, bvh_map)
    if limit is not None:
        motions = motions[:limit]
    if not motions:
        raise CLIError("no motions to track" + (f" (split {split!r})" if split else ""))
    if max_frames is not None:
        motions = [m.slice(0, max_frames) for m in motions]
    refs = []
    for m in motions:
        try:
            refs.append(emb.retarget(m))
        except (ValueError, KeyError) as e:
            raise CLIError(f"{m.name}: cannot retarget to {e_name} ({_first_line(e)})") from None
    conditions = _conditions(refs, emb, control_joints, control_density, seed) if control is not None \
        else [None] * len(refs)
    tasks = [TrackTask.from_motion(r, tracker=t_name, tracker_params=t_params, embodiment=e_name,
                                   embodiment_params=e_params, condition=c, seed=seed) for r, c in zip(refs, conditions)]

    out.mkdir(parents=True, exist_ok=True)
    walls: dict[int, float] = {}

    def on_result(i, result, resumed):
        walls[i] = float(result.info.get("wall_seconds", float("nan")))

    ex = make_executor("serial" if workers == 1 else "process", workers=workers)
    t0 = time.perf_counter()
    with ex:
        results = track_many(tasks, ex, out_dir=out, progress=progress, resume=resume, on_result=on_result)
    elapsed = time.perf_counter() - t0
    rows = [_row(r, walls.get(i, float("nan")), conditions[i]) for i, r in enumerate(results)]
    for i, row in enumerate(rows):
        row["file"] = result_filename(i, tasks[i].name, len(tasks))

    ctl = control is not None
    typer.echo(f"{'clip':<40} {'frames':>6} {'ok':>3} {'reason':<28} {'mean cm':>8} {'max cm':>8}"
               + (f" {'control cm':>10}" if ctl else "") + f" {'wall s':>7}")
    for row in rows:
        typer.echo(f"{row['clip'][:40]:<40} {row['tracked_frames']:>3}/{row['frames']:<3} "
                   f"{'yes' if row['success'] else 'no':>3} {row['reason'][:28]:<28} "
                   f"{row['mean_body_error_cm']:>8.2f} {row['max_body_error_cm']:>8.2f}"
                   + (f" {row['control_error_cm']:>10.2f}" if ctl else "") + f" {row['wall_seconds']:>7.2f}")
    n_ok = sum(r["success"] for r in rows)
    summary = {"tracker": {"name": t_name, "params": t_params}, "embodiment": {"name": e_name, "params": e_params},
               "workers": workers, "seed": seed, "clips": len(rows), "successes": n_ok,
               "success_rate": n_ok / len(rows), "wall_seconds": elapsed,
               "mean_body_error_cm": float(sum(r["mean_body_error_cm"] for r in rows) / len(rows)),
               "control": None if not ctl else {"joints": control, "density": control_density},
               "rows": rows, "videos": []}
    _write_json(out / "summary.json", summary)  # before the videos: a failed rendering loses no result
    if video:
        from physmodpo_core.render import render_motions

        vdir = out / "videos"
        vdir.mkdir(exist_ok=True)
        for i, r in enumerate(results[:video]):
            path = vdir / f"{Path(rows[i]['file']).stem}.mp4"
            try:
                render_motions(emb, [r.reference, r.motion], path, width=320, height=240)
            except Exception as e:
                raise CLIError(f"rendering {path.name} failed ({e}); the results and summary.json "
                               f"are in {out}") from e
            summary["videos"].append(str(path))
            _write_json(out / "summary.json", summary)
    typer.echo(f"{len(rows)} clips, {n_ok} tracked to the end ({100 * n_ok / len(rows):.0f}%), "
               f"{elapsed:.1f} s with {workers} worker(s) -> {out}")


@domain_errors
def render(
    source: Annotated[str, typer.Argument(help="A track result (.npz), a motion dataset (.npz) or 'default'.")],
    out: Annotated[Path, typer.Option("--out", help="Video file (.mp4 or .gif).")] = Path("render.mp4"),
    layout: Annotated[str, typer.Option("--layout", help="side (next to each other) or overlay.")] = "side",
    clip: Annotated[Optional[str], typer.Option("--clip", help="Clip name or index in a motion file.")] = None,
    embodiment: Annotated[Optional[str], typer.Option("--embodiment", help="Embodiment (default: the result's, "
                                                                           "else smpl).")] = None,
    max_frames: Annotated[Optional[int], typer.Option("--max-frames", help="Render at most this many frames.")] = None,
    width: Annotated[int, typer.Option("--width")] = 480,
    height: Annotated[int, typer.Option("--height")] = 360,
) -> None:
    """Render a saved track result (reference and tracked) or a motion clip to a video."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from physmodpo_core.registry import get_registry
    from physmodpo_core.trackio import is_track_result_file, load_track_result

    if out.suffix.lower() not in VIDEO_SUFFIXES:
        raise CLIError(f"{out}: video must end in .mp4 or .gif")
    if layout not in ("side", "overlay"):
        raise CLIError(f"--layout must be 'side' or 'overlay', got {layout!r}")
    if max_frames is not None and max_frames < 1:
        raise CLIError(f"--max-frames must be positive, got {max_frames}")
    if width < 16 or height < 16:
        raise CLIError("--width and --height must be at least 16")
    reg = get_registry()
    path = Path(source)
    if source != "default" and not path.is_file():
        raise CLIError(f"{source}: no such file")
    if source != "default" and is_track_result_file(path):
        result = load_track_result(path)
        name = embodiment or str(result.info.get("embodiment", "smpl"))
        params = result.info.get("embodiment_params", {}) if embodiment is None else {}
        emb = reg.create("embodiment", name, dict(params or {}))
        motions = [result.reference, result.motion]
    else:
        from physmodpo_core.data.dataset import load_default, load_motions

        if source == "default":
            pool = load_default()
        elif path.suffix.lower() == ".npz":
            try:
                pool = load_motions(path)
            except (OSError, KeyError, ValueError) as e:
                raise CLIError(f"{source}: neither a track result nor a motion dataset ({_first_line(e)})") from None
        else:
            raise CLIError(f"{source}: not a track result or motion dataset (.npz)")
        if not pool:
            raise CLIError(f"{source}: holds no clips")
        if clip is None:
            picked = pool[0]
        elif clip.isdigit():
            if int(clip) >= len(pool):
                raise CLIError(f"--clip {clip}: {source} holds {len(pool)} clips")
            picked = pool[int(clip)]
        else:
            found = [m for m in pool if m.name == clip]
            if not found:
                raise CLIError(f"--clip {clip!r}: no such clip in {source}")
            picked = found[0]
        emb = reg.create("embodiment", embodiment or "smpl", {})
        motions = [emb.retarget(picked)]
    if max_frames is not None:
        motions = [m.slice(0, max_frames) for m in motions]
    from physmodpo_core.render import render_motions

    out.parent.mkdir(parents=True, exist_ok=True)
    render_motions(emb, motions, out, width=width, height=height, layout=layout)
    typer.echo(f"rendered {motions[0].name or 'motion'} ({len(motions)} bodies, {layout}) to {out}")
