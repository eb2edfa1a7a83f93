"""What continuing the kept plan's rollout saves the lookahead, and that it changes nothing.

    python benchmarks/lookahead_continuation.py --jobs 2                  # SMPL, test split, 8 samples
    python benchmarks/lookahead_continuation.py --embodiment unitree-g1 --only walk,bow --seconds 3

Each clip is tracked twice in the same process, one right after the other: with the lookahead as
it is (``lookahead_continue`` at its default) and with every rollout done anew
(``lookahead_continue=0``). Prints, per content label, how many of the two tracked motions are
identical (bit for bit), how many clips are held, the control steps simulated in rollouts anew and
continued with their ratio, and the wall times with theirs; then the totals. Acrobatic clips are left out, as in ``quick_eval.py``. The
figures are this machine's; the steps and the identity are not.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import multiprocessing as mp
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from quick_eval import parse_sets, wanted_clips

_STATE: dict = {}


def _work(job):
    i, emb_name, overrides, seconds, seed, split = job
    from physmodpo_core import get_registry
    from physmodpo_core.data.dataset import load_default

    if "trackers" not in _STATE:
        reg = get_registry()
        _STATE["trackers"] = [reg.create("tracker", "mujoco-wbc", {**overrides, **extra})
                              for extra in ({}, {"lookahead_continue": 0.0})]
        _STATE["emb"] = reg.create("embodiment", emb_name, {})
        _STATE["clips"] = load_default(split)
        first = _STATE["clips"][0].slice(0, 10)  # model build and compiled kernels: untimed
        for tr in _STATE["trackers"]:
            tr.track(_STATE["emb"].retarget(first) if emb_name != "smpl" else first, _STATE["emb"])
    m = _STATE["clips"][i]
    if seconds > 0:
        m = m.slice(0, min(m.n_frames, int(seconds * m.fps) + 1))
    emb = _STATE["emb"]
    ref = emb.retarget(m) if emb_name != "smpl" else m
    out = []
    for tr in _STATE["trackers"]:
        t0 = time.perf_counter()
        r = tr.track(ref, emb, seed=seed)
        out.append((r, time.perf_counter() - t0))
    (a, wa), (b, wb) = out
    same = a.motion.n_frames == b.motion.n_frames and np.array_equal(a.motion.positions, b.motion.positions)
    return (i, str(m.meta.get("content", "?")), same, bool(a.success), int(a.info["lookahead_steps"]),
            int(b.info["lookahead_steps"]), int(a.info["lookahead_continued"]), wa, wb, a.motion.n_frames / m.fps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--embodiment", default="smpl")
    ap.add_argument("--split", default="test")
    ap.add_argument("--set", action="append", default=[], help="tracker param override key=value (repeatable)")
    ap.add_argument("--only", default="", help="comma-separated content labels (substring match)")
    ap.add_argument("--seconds", type=float, default=0.0, help="track only the first seconds of each clip")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="tracker seed (the lookahead's sampling)")
    args = ap.parse_args(argv)

    from physmodpo_core import get_registry
    from physmodpo_core.data.dataset import load_default

    overrides = {"lookahead_samples": 8, **parse_sets(args.set)}
    if "lookahead_continue" in overrides:
        raise SystemExit("--set lookahead_continue: this benchmark sets it itself (default, then 0)")
    try:  # a bad name or value fails here, once, not in every worker
        if get_registry().create("tracker", "mujoco-wbc", overrides).params.lookahead_samples < 1:
            raise ValueError("lookahead_samples must be at least 1 here: without lookahead nothing is continued")
        get_registry().create("embodiment", args.embodiment, {})
    except Exception as e:
        raise SystemExit(f"{type(e).__name__}: {e}")
    clips = load_default(args.split)
    only = [s for s in args.only.split(",") if s]
    idx = wanted_clips(clips, only)
    if not idx:
        raise SystemExit(f"no clip of the {args.split} split matches --only {args.only!r}")
    jobs = [(i, args.embodiment, overrides, args.seconds, args.seed, args.split) for i in idx]
    t0 = time.perf_counter()
    rows = []
    with mp.get_context("fork").Pool(args.jobs) if args.jobs > 1 else contextlib.nullcontext() as pool:
        for r in (pool.imap_unordered(_work, jobs) if pool is not None else map(_work, jobs)):
            rows.append(r)
            print(f"\r{len(rows)}/{len(jobs)} clips", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    elapsed = time.perf_counter() - t0
    rows.sort()
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r[1]].append(r)
    head = (f"{'content':<22} {'clips':>5} {'identical':>9} {'held':>5} {'steps anew':>10} {'steps cont':>10} "
            f"{'steps ratio':>11} {'wall anew s':>11} {'wall cont s':>11} {'speed-up':>9}")
    print(f"mujoco-wbc on {args.embodiment}, {args.split} split, params {overrides}")
    print(head)

    def line(name, g):
        steps_new, steps_cont = sum(r[5] for r in g), sum(r[4] for r in g)
        wall_new, wall_cont = sum(r[8] for r in g), sum(r[7] for r in g)
        print(f"{name:<22} {len(g):>5} {sum(r[2] for r in g):>9} {sum(r[3] for r in g):>5} {steps_new:>10} "
              f"{steps_cont:>10} {steps_new / max(steps_cont, 1):>11.2f} {wall_new:>11.1f} {wall_cont:>11.1f} "
              f"{wall_new / max(wall_cont, 1e-9):>9.2f}")

    for k in sorted(groups):
        line(k, groups[k])
    line("ALL", rows)
    tracked = sum(r[9] for r in rows)
    print(f"{tracked:.0f} s tracked; continued rollouts: {sum(r[6] for r in rows)}; "
          f"real time per process: {tracked / max(sum(r[8] for r in rows), 1e-9):.2f}x anew, "
          f"{tracked / max(sum(r[7] for r in rows), 1e-9):.2f}x continued ({elapsed:.0f} s elapsed, {args.jobs} job(s))")
    differ = [clips[r[0]].name for r in rows if not r[2]]
    if differ:
        print("motions that differ:", ", ".join(differ))
    return 0


if __name__ == "__main__":
    sys.exit(main())
