"""Real motion capture after simulation: how well a tracker realises real clips, how fast, and
whether it catches implausible input.

    python benchmarks/track_real.py                          # SMPL, embedded test split + DeepMimic clips
    python benchmarks/track_real.py --embodiments smpl,unitree-g1,unitree-h1 --trackers mujoco-wbc,pybullet-wbc
    python benchmarks/track_real.py --set lookahead_samples=8 --pool 0 --implausible 0   # with lookahead (slow)

Prints four tables:

1. per content label: clips, success rate (no fall, mean body error under 0.5 m throughout),
   mean body position error over all clips (failed ones up to their end) and over the clips
   held (PHC-style evaluations print both), max body position error, the error relative to the
   root (the pose without its placement, PHC's MPJPE), foot-skating ratio and
   jerk of the tracked motion against the reference's own; acrobatic clips (DeepMimic
   backflip, cartwheel, roll, ...) apart from the rest;
2. speed: tracked seconds per wall-clock second on one core, and the ratio of a tracked
   second's cost to the raw simulation of the same model, timestep and contacts: the time the
   tracker spent in the simulator's step functions (``info["physics_seconds"]``), and two
   external references timed after each clip, raw ``mj_step`` replayed from the tracked frames'
   states and the body standing still (fewer contacts); and the retargeting speed;
3. the project's executor with one worker against two processes on the same clips
   (throughput and whether the results are identical);
4. implausible input: the same clips with the feet made to skate, the body lifted 10 cm and
   time-stretched 3x faster, against the originals.
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from quick_eval import held_mean, wanted  # noqa: E402 (benchmarks/ is on the path when a script there runs)


def _feet(emb) -> tuple[list[int], np.ndarray]:
    """The skeleton joints the skating ratio watches, and how far each stands above the floor when its
    foot is flat on it (subtracted from its height before the ratio's 5 cm contact test).

    SMPL's toe joints are measured as they are, as the ratio is defined for the human skeleton. A
    robot's foot body origin is its ankle, 7 cm above the sole on the H1 (3.5 cm on the G1), so
    measured as it is the H1's feet never counted as near the floor and its ratio read 0 on
    every clip, the reference's own too; a robot foot is therefore measured at its sole.
    """
    names = emb.skeleton.joint_names
    if "left_foot" in names:
        return [names.index(n) for n in ("left_foot", "right_foot")], np.zeros(2)
    soles = getattr(emb, "sole_points", {})  # keyed by the foot bodies
    want = [n for n in names if n in soles]
    if len(want) != 2:
        raise ValueError(f"{emb.name}: expected two feet with sole points, found {want}")
    depth = np.array([max(0.0, -float(np.min(soles[n][:, 2]))) for n in want])
    return [names.index(n) for n in want], depth


def _clips(split: str, limit: int, deepmimic: bool):
    from physmodpo_core.data.dataset import load_default

    clips = [(m, str(m.meta.get("content", "?"))) for m in load_default(split=split)]
    if limit:
        clips = clips[:: max(1, len(clips) // limit)][:limit]
    if deepmimic:
        from physmodpo_core.data.deepmimic import import_deepmimic

        for motion, _ in import_deepmimic():
            clips.append((motion, f"deepmimic-{motion.name.replace('humanoid3d_', '')}"))
    return clips


def _skating(positions: np.ndarray, feet, fps: float) -> float:
    """The foot skating ratio of ``positions`` (T, J, 3) with ``feet`` from :func:`_feet`."""
    from physmodpo_core.metrics import foot_skating_ratio

    joints, depth = feet
    p = np.array(positions, dtype=np.float64)
    p[:, joints, 2] -= depth
    return foot_skating_ratio(p, fps, joints)


def _row(label, results, feet, fps):
    """One table row; ``feet`` is :func:`_feet`'s (joints, heights above the floor when flat)."""
    from physmodpo_core.metrics import jerk
    from physmodpo_core.tracking import local_body_error

    ok = [r.success for r in results]
    mean_err = [float(np.mean(r.diagnostics["body_pos_error"])) for r in results]
    local = [float(np.mean(local_body_error(r.motion.positions, r.reference.positions[: r.motion.n_frames])))
             for r in results]
    max_err = [float(np.max(r.diagnostics["body_pos_error"])) for r in results]
    skate = [_skating(r.motion.positions, feet, fps) for r in results]
    skate_ref = [_skating(r.reference.positions, feet, fps) for r in results]
    jerk_t = [jerk(r.motion.positions, fps) for r in results]
    jerk_r = [jerk(r.reference.positions[: r.motion.n_frames], fps) for r in results]
    return (f"{label:<28} {len(results):>5} {np.mean(ok):>8.2f} {100 * np.mean(mean_err):>9.1f} "
            f"{held_mean(mean_err, ok):>8} {100 * np.max(max_err):>8.1f} {100 * np.mean(local):>8.1f} "
            f"{np.mean(skate):>7.3f} {np.mean(skate_ref):>7.3f} "
            f"{np.mean(jerk_t):>8.0f} {np.mean(jerk_r):>8.0f}")


class _RawStepper:
    """Raw physics of the tracker's model at its physics rate outside the tracker, timed per clip right
    after the clip is tracked, so that both measurements see the machine in the same state (a single
    raw run after all the tracking drifted by up to 30% against it on a shared machine).

    The main ratio needs neither: the tracker times its own calls into the simulator
    (``info["physics_seconds"]``), which is the raw simulation of exactly the tracked seconds.
    These two are external checks on it. :meth:`replay` steps the body from every tracked frame's
    state for one frame's time under a joint PD holding that pose, so the raw steps meet the floor
    where the tracked body did. :meth:`standing` steps the body standing still from its rest pose,
    with fewer contacts; it was this benchmark's first measure.
    """

    def __init__(self, tracker, emb):
        import mujoco

        from physmodpo_plugins.trackers.mujoco_wbc import prepare_model

        self.mj = mujoco
        self.model, _, _ = prepare_model(emb, tracker.params)
        self.data = mujoco.MjData(self.model)
        self.rest = emb.rest_qpos()
        self.hold = [self.model.jnt_qposadr[self.model.actuator_trnid[k, 0]] for k in range(self.model.nu)]
        self.vel = np.zeros(self.model.nv)

    def standing(self, simulated: float) -> float:
        """Wall time of ``simulated`` seconds of raw ``mj_step`` from the rest pose."""
        mj, model, data = self.mj, self.model, self.data
        mj.mj_resetData(model, data)
        data.qpos[:] = self.rest
        mj.mj_forward(model, data)
        data.ctrl[:] = data.qpos[self.hold]
        n = int(round(simulated / model.opt.timestep))
        t0 = time.perf_counter()
        for _ in range(n):
            mj.mj_step(model, data)
        return time.perf_counter() - t0

    def replay(self, result) -> float:
        """Wall time of raw ``mj_step`` over the tracked frames of ``result``: one frame's time from each
        frame's state (velocity from the next frame), as many steps as the tracked seconds take."""
        mj, model, data = self.mj, self.model, self.data
        q = np.asarray(result.motion.extras["qpos"], dtype=np.float64)
        fps = result.motion.fps
        per_frame = int(round(1.0 / (fps * model.opt.timestep)))
        self.vel[:] = 0.0
        total = 0.0
        for f in range(len(q)):
            mj.mj_resetData(model, data)
            data.qpos[:] = q[f]
            if f + 1 < len(q):
                mj.mj_differentiatePos(model, self.vel, 1.0 / fps, q[f], q[f + 1])
            data.qvel[:] = self.vel
            data.ctrl[:] = q[f][self.hold]
            mj.mj_forward(model, data)
            t0 = time.perf_counter()
            for _ in range(per_frame):
                mj.mj_step(model, data)
            total += time.perf_counter() - t0
        return total


def _variants(m):
    """The clip and three implausible versions of it."""
    from physmodpo_core.types import Motion

    t = np.arange(m.n_frames) / m.fps
    slide = m.root_pos.copy()
    slide[:, 0] += 1.0 * t  # the whole body glides forward at 1 m/s on top of its own motion: feet skate
    lifted = m.root_pos + np.array([0.0, 0.0, 0.10])
    idx = np.arange(0, m.n_frames, 3)
    fast = Motion(m.skeleton, m.fps, m.root_pos[idx], m.rotations[idx], name=m.name, meta=m.meta)
    return {"original": m, "feet skate (+1 m/s)": m.replace(root_pos=slide),
            "lifted 10 cm": m.replace(root_pos=lifted), "3x faster": fast}


def _pool_table(motions, tracker: str, repeats: int = 3, params: dict | None = None) -> None:
    """Throughput of the project's executor with one worker and with two, on the same tasks.

    Each executor first runs a few short warm-up tasks (a worker process imports the project and
    builds its tracker once, then keeps it), so the table shows the steady-state throughput; the
    cold column includes that start. The two then track the tasks in turn, ``repeats`` times each,
    and each keeps its median wall time: a shared machine's speed drifts within seconds, and one
    short run of each gave anything from 1.65x to 2.11x.
    """
    import statistics

    from physmodpo_core.executor import ProcessPoolExecutor, SerialExecutor, TrackTask, track_many
    from physmodpo_core.trackio import track_results_equal

    tasks = [TrackTask.from_motion(m, tracker=tracker, tracker_params=params) for m in motions]
    warm = [TrackTask.from_motion(m.slice(0, 10), tracker=tracker, tracker_params=params) for m in motions[:4]]
    labels = ("1 worker (serial)", "2 workers (processes)")
    with SerialExecutor() as serial, ProcessPoolExecutor(2) as pool:
        executors = (serial, pool)
        starts, walls, results = [], [[], []], [None, None]
        for ex in executors:
            t0 = time.perf_counter()
            track_many(warm, ex, progress=False)
            starts.append(time.perf_counter() - t0)
        for _ in range(repeats):
            for i, ex in enumerate(executors):
                t0 = time.perf_counter()
                results[i] = track_many(tasks, ex, progress=False)
                walls[i].append(time.perf_counter() - t0)
    rows = [(labels[i], sum(r.motion.n_frames / r.motion.fps for r in results[i]), statistics.median(walls[i]),
             starts[i]) for i in range(2)]
    same = all(track_results_equal(a, b) for a, b in zip(results[0], results[1]))
    print(f"\n== executor: 1 worker against 2 ({tracker} on SMPL, {len(tasks)} clips, median of {repeats} "
          f"alternating runs) ==")
    print(f"{'executor':<24} {'tracked s':>10} {'wall s':>8} {'tracked s / wall s':>19} {'start s':>8} "
          f"{'cold tracked s / wall s':>24}")
    for label, tracked, wall, start in rows:
        print(f"{label:<24} {tracked:>10.1f} {wall:>8.1f} {tracked / wall:>19.2f} {start:>8.1f} "
              f"{tracked / (wall + start):>24.2f}")
    print(f"2 workers / 1 worker throughput: {rows[0][2] / rows[1][2]:.2f}x warm, "
          f"{(rows[0][2] + rows[0][3]) / (rows[1][2] + rows[1][3]):.2f}x cold; results identical: {same}")
    print("(start: the warm-up tasks, which include starting the workers; a worker keeps its tracker)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--embodiments", default="smpl")
    ap.add_argument("--trackers", default="mujoco-wbc", help="comma-separated, e.g. mujoco-wbc,pybullet-wbc")
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=0, help="clips of the split (0 = all)")
    ap.add_argument("--no-deepmimic", action="store_true")
    ap.add_argument("--implausible", type=int, default=6, help="clips in the implausible-input table")
    ap.add_argument("--pool", type=int, default=16, help="clips in the 1-against-2-workers table (0 = skip)")
    ap.add_argument("--pool-repeats", type=int, default=3, help="alternating runs of each executor in that table")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="tracker param override for every table (repeatable), e.g. lookahead_samples=8")
    args = ap.parse_args(argv)
    if args.pool_repeats < 1:
        raise SystemExit("--pool-repeats must be >= 1")
    from quick_eval import parse_sets

    params = parse_sets(args.set)

    import torch

    torch.set_num_threads(1)
    from physmodpo_core import get_registry

    reg = get_registry()
    for tname in args.trackers.split(","):
        try:  # a bad name or param fails here, before any clip is tracked
            reg.create("tracker", tname, params)
        except Exception as e:
            raise SystemExit(f"--trackers/--set: {e}")
    clips = _clips(args.split, args.limit, not args.no_deepmimic)
    if params:
        print("tracker params: " + ", ".join(f"{k}={v}" for k, v in sorted(params.items())))
    print(f"{len(clips)} clips ({args.split} split{' + DeepMimic' if not args.no_deepmimic else ''})\n")
    speed_rows = []
    first_call: dict[str, float] = {}
    retargeted: dict = {}
    retarget_time: dict = collections.defaultdict(lambda: [0.0, 0])  # embodiment -> [seconds, frames]
    for tname, name in [(t, e) for t in args.trackers.split(",") for e in args.embodiments.split(",")]:
        tracker = reg.create("tracker", tname, params)
        emb = reg.create("embodiment", name, {})
        feet = _feet(emb)
        groups: dict[str, list] = collections.defaultdict(list)
        wall = tracked = ctrl = raw = standing = physics = 0.0
        stepper = _RawStepper(tracker, emb)
        # the first track in a process builds the embodiment's model and loads the compiled kernels: timed
        # apart, so that the speed table shows the cost of a tracked second
        t0 = time.perf_counter()
        tracker.track(emb.retarget(clips[0][0].slice(0, 10)), emb)
        first_call[f"{tname}/{name}"] = time.perf_counter() - t0
        for i, (motion, label) in enumerate(clips):
            if (name, i) not in retargeted:
                retargeted[(name, i)] = emb.retarget(motion)
                seconds = retargeted[(name, i)].meta.get("retarget_seconds")
                if seconds is not None:
                    retarget_time[name][0] += float(seconds)
                    retarget_time[name][1] += retargeted[(name, i)].n_frames
            ref = retargeted[(name, i)]
            t0 = time.perf_counter()
            r = tracker.track(ref, emb)
            wall += time.perf_counter() - t0
            tracked += r.motion.n_frames / ref.fps
            raw += stepper.replay(r)
            standing += stepper.standing(r.motion.n_frames / ref.fps)
            ctrl += float(r.info.get("controller_seconds", 0.0))
            physics += float(r.info.get("physics_seconds", 0.0))
            acro = not wanted(label)
            groups[("acrobatic: " if acro else "") + label].append(r)
        print(f"== {tname} on {name} ==")
        print(f"{'content':<28} {'clips':>5} {'success':>8} {'mean cm':>9} {'held cm':>8} {'max cm':>8} "
              f"{'local cm':>8} {'skate':>7} {'ref sk':>7} {'jerk':>8} {'ref jerk':>8}")
        normal = [r for k, v in groups.items() if not k.startswith("acrobatic") for r in v]
        acro = [r for k, v in groups.items() if k.startswith("acrobatic") for r in v]
        for label in sorted(groups):
            print(_row(label, groups[label], feet, 30.0))
        if normal:
            print(_row("ALL non-acrobatic", normal, feet, 30.0))
        if acro:
            print(_row("ALL acrobatic", acro, feet, 30.0))
        speed_rows.append((f"{tname}/{name}", tracked, wall, physics, raw, standing, ctrl))
        print()

    print("== speed (one core) ==")
    print(f"{'tracker/embodiment':<26} {'tracked s':>10} {'wall s':>8} {'x real time':>12} {'physics s':>10} "
          f"{'cost / physics':>15} {'replay s':>9} {'cost / replay':>14} {'standing s':>11} {'cost / standing':>16} "
          f"{'controller s':>13}")
    for name, tracked, wall, physics, raw, standing, ctrl in speed_rows:
        print(f"{name:<26} {tracked:>10.1f} {wall:>8.1f} {tracked / wall:>12.1f} {physics:>10.2f} "
              f"{wall / max(physics, 1e-9):>15.2f} {raw:>9.2f} {wall / raw:>14.2f} {standing:>11.2f} "
              f"{wall / standing:>16.2f} {ctrl:>13.1f}")
    print("(physics s: the time the tracker spent inside the simulator's step functions, the raw simulation of the\n"
          " tracked seconds with their own contacts (for PyBullet: its stepSimulation); replay s: raw mj_step of the same\n"
          " model and timestep, from every tracked frame's state for one frame's time under a joint PD holding the pose;\n"
          " standing s: the same model standing still from its rest pose (fewer contacts); replay and standing are timed\n"
          " after each clip and are MuJoCo's for PyBullet trackers too; controller s: the part of the wall time spent\n"
          " computing torques)")
    print("first track in the process (model build, compiled kernels loaded; not in the table): "
          + ", ".join(f"{k} {v:.2f} s" for k, v in first_call.items()))
    for name, (seconds, frames) in retarget_time.items():
        print(f"retargeting SMPL -> {name} (keypoint IK): {frames / max(seconds, 1e-9):.0f} frames/s "
              f"({frames} frames in {seconds:.1f} s)")

    if args.pool:
        _pool_table([m for m, label in clips if wanted(label)][: args.pool],
                    args.trackers.split(",")[0], args.pool_repeats, params)

    if args.implausible:
        emb = reg.create("embodiment", "smpl", {})
        tracker = reg.create("tracker", args.trackers.split(",")[0], params)
        chosen = [m for m, label in clips if not label.startswith("deepmimic")][: args.implausible]
        print(f"\n== implausible input ({args.trackers.split(',')[0]} on SMPL) ==")
        print(f"{'variant':<22} {'clips':>5} {'success':>8} {'mean cm':>9} {'tracked share':>14}")
        table = collections.defaultdict(list)
        for m in chosen:
            for k, v in _variants(m).items():
                r = tracker.track(v, emb)
                table[k].append((r.success, float(np.mean(r.diagnostics["body_pos_error"])),
                                 r.motion.n_frames / v.n_frames))
        for k, rows in table.items():
            print(f"{k:<22} {len(rows):>5} {np.mean([x[0] for x in rows]):>8.2f} "
                  f"{100 * np.mean([x[1] for x in rows]):>9.1f} {np.mean([x[2] for x in rows]):>14.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
