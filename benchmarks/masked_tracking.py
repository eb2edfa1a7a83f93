"""Masked tracking (``mujoco-hover`` / ``pybullet-hover``, the HOVER role) on real clips.

    python benchmarks/masked_tracking.py --jobs 2                         # mujoco-hover, SMPL, test split
    python benchmarks/masked_tracking.py --tracker pybullet-hover --limit 12
    python benchmarks/masked_tracking.py --set target_freq=8 --densities 0.25

Each non-acrobatic clip of the split (its first ``--max-frames``) becomes spatial-control
conditions at its own joint positions: the given joint sets (``cross`` draws a random non-empty
subset of OmniControl's six per clip) at each control density (the share of frames a joint is
controlled on, drawn with the seed). Each condition is tracked twice with the masked tracker:
with the clip itself as the reference (the posture it should keep where nothing is controlled),
and from a still standing reference (the spatial-control task's physics-only baseline, which
has nothing but the targets to go on). Prints per setting the share of episodes held, the mean
control error (the controlled joints' distance from their targets on the controlled frames, as
``physmodpo_core.control.control_error``) and the share of conditions whose control error
exceeds 0.5 m, with the speed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from quick_eval import parse_sets, run_jobs, wanted_clips  # noqa: E402 (benchmarks/ is on the path when a script there runs)

_STATE: dict = {}


def _work(job):
    """Track clip ``i`` under one condition from its clip and from standing: (i, setting, results)."""
    i, tracker_name, overrides, joints, density, seed, max_frames = job
    from physmodpo_core import get_registry
    from physmodpo_core.control import control_error, make_conditions
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.evaluate_run import standing_reference

    key = (tracker_name, tuple(sorted(overrides.items())))
    if _STATE.get("key") != key:
        reg = get_registry()
        _STATE["key"] = key
        _STATE["tracker"] = reg.create("tracker", tracker_name, overrides)
        _STATE["emb"] = reg.create("embodiment", "smpl", {})
        _STATE["clips"] = load_default(_STATE.get("split", "test"))
        train = load_default("train")  # the baseline's posture: the stillest first frame, as evaluate_run takes it
        still = [np.abs(np.diff(m.positions[:5], axis=0)).sum() for m in train]
        _STATE["pose"] = train[int(np.argmin(still))].slice(0, 1)
    clip = _STATE["clips"][i]
    clip = clip.slice(0, min(clip.n_frames, max_frames))
    cond = make_conditions([clip], density=density, joints=() if joints == "cross" else tuple(joints.split("+")),
                           max_frames=clip.n_frames, seed=seed + i)[0]
    out = []
    for ref in (clip, standing_reference(cond, _STATE["pose"])):
        t0 = time.perf_counter()
        r = _STATE["tracker"].track(ref, _STATE["emb"], condition=cond)
        out.append((bool(r.success), control_error(r.motion, cond), r.motion.n_frames / ref.fps,
                    time.perf_counter() - t0))
    return i, (joints, density), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tracker", default="mujoco-hover")
    ap.add_argument("--split", default="test")
    ap.add_argument("--limit", type=int, default=0, help="at most this many clips (0 = all)")
    ap.add_argument("--max-frames", type=int, default=196, help="the first frames of each clip (OmniControl's 196)")
    ap.add_argument("--joints", default="pelvis,left_wrist+right_wrist,cross",
                    help="comma-separated joint sets, joints within a set joined by +; cross = random per clip")
    ap.add_argument("--densities", default="1.0,0.25", help="comma-separated shares of the frames controlled")
    ap.add_argument("--set", action="append", default=[], help="tracker param override key=value (repeatable)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from physmodpo_core import get_registry
    from physmodpo_core.control import joint_indices
    from physmodpo_core.data.dataset import load_default

    overrides = parse_sets(args.set)
    try:
        tracker = get_registry().create("tracker", args.tracker, overrides)
        if not getattr(tracker.params, "masked", False):
            raise ValueError(f"{args.tracker} is not a masked tracker (take mujoco-hover or pybullet-hover)")
        joint_sets = [s.strip() for s in args.joints.split(",") if s.strip()]
        for s in joint_sets:
            if s != "cross":
                joint_indices(s.split("+"))
        densities = [float(d) for d in args.densities.split(",")]
        if not densities or not all(0.0 < d <= 1.0 for d in densities):
            raise ValueError(f"densities must be in (0, 1], got {args.densities}")
    except Exception as e:
        raise SystemExit(f"error: {e}")
    _STATE["split"] = args.split
    idx = wanted_clips(load_default(args.split))
    if args.limit > 0:
        idx = idx[:: max(1, len(idx) // args.limit)][: args.limit]  # spread over the split's contents
    jobs = [(i, args.tracker, overrides, s, d, args.seed, args.max_frames) for s in joint_sets for d in densities
            for i in idx]
    print(f"{args.tracker}: {len(idx)} clips of the {args.split} split (first {args.max_frames} frames), "
          f"{len(joint_sets)} joint sets x {len(densities)} densities, {len(jobs)} conditions, each from its clip "
          f"and from standing")
    t0 = time.perf_counter()
    rows = run_jobs(_work, jobs, args.jobs)
    elapsed = time.perf_counter() - t0
    print(f"\n{'joints':<26} {'density':>7} | {'from the clip: held':>19} {'control cm':>10} | "
          f"{'from standing: held':>19} {'control cm':>10} {'> 0.5 m':>8}")
    for s in joint_sets:
        for d in densities:
            got = [r[2] for r in rows if r[1] == (s, d)]
            clip_ok = np.mean([g[0][0] for g in got])
            clip_err = 100 * np.nanmean([g[0][1] for g in got])
            base_ok = np.mean([g[1][0] for g in got])
            base = np.array([g[1][1] for g in got])
            print(f"{s.replace('+', ','):<26} {d:>7.2f} | {clip_ok:>19.2f} {clip_err:>10.1f} | {base_ok:>19.2f} "
                  f"{100 * np.nanmean(base):>10.1f} {np.mean(base > 0.5):>8.2f}")
    tracked = sum(g[k][2] for r in rows for g in [r[2]] for k in range(2))
    wall = sum(g[k][3] for r in rows for g in [r[2]] for k in range(2))
    print(f"(held: episodes run to the end; control cm: mean over the conditions; > 0.5 m: the share of conditions "
          f"whose control error exceeds 0.5 m)\nspeed: {tracked / max(wall, 1e-9):.1f}x real time per process "
          f"({tracked:.0f} s tracked, {elapsed:.0f} s elapsed, {args.jobs} job(s))")
    return 0


if __name__ == "__main__":
    sys.exit(main())
