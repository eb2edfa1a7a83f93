"""Quick tracker evaluation: success rate and mean body error per content label on a split.

    python benchmarks/quick_eval.py                                   # mujoco-wbc, SMPL, test split
    python benchmarks/quick_eval.py --set control_hz=120 --jobs 2     # params overrides, two processes
    python benchmarks/quick_eval.py --only walk,run --seconds 4       # some contents, first 4 s of each clip
    python benchmarks/quick_eval.py --set lookahead_samples=8         # the tracker with lookahead (about 30x slower)
    python benchmarks/quick_eval.py --only run,dash --emb-set torque_scale=3 --set lookahead_samples=8  # a stronger body

Acrobatic clips (:data:`ACROBATIC`, which ``track_real.py`` reports apart) are left out. Prints
one row per content (the mean body error over all its clips and over those held), the totals,
the failure reasons and the speed (tracked seconds per wall second per process, and the tracks'
wall time over the time spent in the simulator's step functions; each process's first, untimed
track builds the model and loads the compiled kernels).
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

ACROBATIC = ("backflip", "cartwheel", "roll", "getup", "get-up", "crawl", "spinkick", "spin")


def wanted(content: str, only=()) -> bool:
    """Whether a clip of this content label is tracked: not acrobatic, and containing one of the
    substrings ``only`` where any are given (``--only``)."""
    return not any(a in content for a in ACROBATIC) and (not only or any(s in content for s in only))


def wanted_clips(clips, only=()) -> list[int]:
    """The indices of the clips :func:`wanted` keeps."""
    return [i for i, m in enumerate(clips) if wanted(str(m.meta.get("content", "")), only)]


def run_jobs(work, jobs: list, n_jobs: int) -> list:
    """``work(job)`` for every job, in ``n_jobs`` forked processes (here where 1), in the order they finish."""
    if n_jobs > 1:
        import multiprocessing as mp

        with mp.get_context("fork").Pool(n_jobs) as pool:
            return list(pool.imap_unordered(work, jobs))
    return [work(j) for j in jobs]


def held_mean(errors, held) -> str:
    """The mean of ``errors`` (metres) over the clips ``held``, in cm with one decimal, or "-" where none was."""
    kept = [e for e, ok in zip(errors, held) if ok]
    return f"{100 * float(np.mean(kept)):.1f}" if kept else "-"


def _parse_value(s: str):
    for cast in (int, float):
        try:
            return cast(s)
        except ValueError:
            pass
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    return s


def parse_sets(items) -> dict:
    """``--set key=value`` arguments as a params dict (numbers and booleans parsed)."""
    out = {}
    for kv in items:
        if "=" not in kv:
            raise SystemExit(f"--set expects key=value, got {kv!r}")
        k, v = kv.split("=", 1)
        out[k] = _parse_value(v)
    return out


_STATE: dict = {}


def _work(job):
    i, tracker_name, emb_name, overrides, seconds, seed, emb_params = job
    from physmodpo_core import get_registry
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.tracking import local_body_error

    key = (tracker_name, emb_name, tuple(sorted(overrides.items())), tuple(sorted(emb_params.items())))
    if _STATE.get("key") != key:
        reg = get_registry()
        _STATE["key"] = key
        _STATE["tracker"] = reg.create("tracker", tracker_name, overrides)
        _STATE["emb"] = reg.create("embodiment", emb_name, emb_params)
        _STATE["clips"] = load_default(_STATE.get("split", "test"))
        # the process's first track builds the model and loads the compiled kernels: untimed
        first = _STATE["clips"][0].slice(0, 10)
        _STATE["tracker"].track(_STATE["emb"].retarget(first) if emb_name != "smpl" else first, _STATE["emb"])
    m = _STATE["clips"][i]
    if seconds > 0:
        m = m.slice(0, min(m.n_frames, int(seconds * m.fps) + 1))
    emb = _STATE["emb"]
    ref = emb.retarget(m) if emb_name != "smpl" else m
    t0 = time.perf_counter()
    r = _STATE["tracker"].track(ref, emb, seed=seed)
    wall = time.perf_counter() - t0
    err = r.diagnostics["body_pos_error"]
    local = local_body_error(r.motion.positions, ref.positions[: r.motion.n_frames])
    return (i, str(m.meta.get("content", "?")), bool(r.success), float(np.mean(err)), float(np.max(err)),
            r.failure_reason, int(r.failure_frame), r.motion.n_frames / m.fps, wall, m.name,
            float(r.info.get("physics_seconds", 0.0)), float(np.mean(local)),
            float(np.mean(r.diagnostics.get("angmom_error", [0.0]))),
            int(r.info.get("lookahead_steps", 0)), int(r.info.get("control_steps", 0)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tracker", default="mujoco-wbc")
    ap.add_argument("--embodiment", default="smpl")
    ap.add_argument("--split", default="test")
    ap.add_argument("--set", action="append", default=[], help="param override key=value (repeatable)")
    ap.add_argument("--emb-set", action="append", default=[],
                    help="embodiment param override key=value (repeatable), e.g. torque_scale=2")
    ap.add_argument("--only", default="", help="comma-separated content labels (substring match)")
    ap.add_argument("--seconds", type=float, default=0.0, help="track only the first seconds of each clip")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0, help="tracker seed (the lookahead's sampling)")
    ap.add_argument("--verbose", action="store_true", help="one line per clip")
    args = ap.parse_args(argv)

    from physmodpo_core.data.dataset import load_default

    overrides = parse_sets(args.set)
    _STATE["split"] = args.split
    clips = load_default(args.split)
    only = [s for s in args.only.split(",") if s]
    idx = wanted_clips(clips, only)
    emb_params = parse_sets(args.emb_set)
    if emb_params:
        from physmodpo_core import get_registry

        try:  # a bad name or value fails here, once, not in every worker
            get_registry().create("embodiment", args.embodiment, emb_params)
        except Exception as e:
            raise SystemExit(f"--emb-set: {e}")
    jobs = [(i, args.tracker, args.embodiment, overrides, args.seconds, args.seed, emb_params) for i in idx]
    t0 = time.perf_counter()
    rows = run_jobs(_work, jobs, args.jobs)
    elapsed = time.perf_counter() - t0
    rows.sort()
    groups = collections.defaultdict(list)
    for r in rows:
        groups[r[1]].append(r)
        if args.verbose:
            print(f"  {r[9]:<48} {'ok ' if r[2] else 'FAIL'} mean {100 * r[3]:5.1f} cm max {100 * r[4]:5.1f} cm "
                  f"local {100 * r[11]:5.1f} cm L {r[12]:5.2f} {r[7]:5.1f} s in {r[8]:6.1f} s {r[5]} @ {r[6]}")
    print(f"{'content':<22} {'clips':>5} {'success':>8} {'mean cm':>8} {'held cm':>8} {'max cm':>8} {'local cm':>8}")
    for k in sorted(groups):
        g = groups[k]
        print(f"{k:<22} {len(g):>5} {np.mean([r[2] for r in g]):>8.2f} {100 * np.mean([r[3] for r in g]):>8.1f} "
              f"{held_mean([r[3] for r in g], [r[2] for r in g]):>8} {100 * np.max([r[4] for r in g]):>8.1f} "
              f"{100 * np.mean([r[11] for r in g]):>8.1f}")
    print(f"{'ALL':<22} {len(rows):>5} {np.mean([r[2] for r in rows]):>8.3f} "
          f"{100 * np.mean([r[3] for r in rows]):>8.1f} {held_mean([r[3] for r in rows], [r[2] for r in rows]):>8} "
          f"{100 * np.max([r[4] for r in rows]):>8.1f} {100 * np.mean([r[11] for r in rows]):>8.1f}")
    print("(mean cm: the mean body error over all clips, failed ones up to their end; held cm: over the clips held,\n"
          " as PHC-style evaluations also report it; local cm: the error relative to the root over all clips,\n"
          " the pose without its placement, PHC's MPJPE; L on --verbose lines: the mean distance of the body's angular\n"
          " momentum about its centre of mass from the reference's, kg m^2/s)")
    reasons = collections.Counter(r[5] for r in rows if not r[2])
    if reasons:
        print("failures:", dict(reasons))
    tracked, wall, physics = sum(r[7] for r in rows), sum(r[8] for r in rows), sum(r[10] for r in rows)
    ratio = f"; cost {wall / physics:.2f}x the simulator's own time" if physics > 0 else ""
    print(f"speed: {tracked / max(wall, 1e-9):.1f}x real time per process ({tracked:.0f} s tracked, "
          f"{elapsed:.0f} s elapsed, {args.jobs} job(s){ratio})")
    rolled = sum(r[13] for r in rows)
    if rolled:  # a count the machine's load does not change, unlike the times
        print(f"lookahead: {rolled} control steps simulated in rollouts, "
              f"{rolled / max(sum(r[14] for r in rows), 1):.1f} per control step tracked")
    return 0


if __name__ == "__main__":
    sys.exit(main())
