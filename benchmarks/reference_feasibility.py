"""Are the reference clips dynamically feasible for the simulated body at all?

    python benchmarks/reference_feasibility.py                     # SMPL, test split, per content
    python benchmarks/reference_feasibility.py --smooth 0.03,0.1   # and with heavier reference smoothing
    python benchmarks/reference_feasibility.py --deepmimic         # and PyBullet's DeepMimic clips

For every frame of every non-acrobatic clip, the wrench the root needs for the reference's
accelerations is matched by friction-cone forces at the sole corners the tracker plants
(:func:`physmodpo_plugins.trackers.mujoco_wbc.reference_wrench_residual`). A frame is
*infeasible* when the unmatched force exceeds 10% of the body's weight or the unmatched moment
5 cm times the weight. No tracker that moves the body with joint torques alone can follow such
frames exactly; it has to deviate from the reference there and stay balanced. Prints, per content
label and smoothing, the share of infeasible frames and the mean unmatched moment (cm).
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import sys

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from quick_eval import run_jobs, wanted, wanted_clips  # noqa: E402 (benchmarks/ is on the path when a script there runs)


def _clip(source, split: str):
    """The motion of a job's ``source``: an index into the split, or a DeepMimic file's path."""
    if isinstance(source, int):
        from physmodpo_core.data.dataset import load_default

        return load_default(split)[source]
    return _deepmimic_clip(source)


@functools.lru_cache(maxsize=None)
def _deepmimic_clip(path: str):
    """A DeepMimic clip fitted to SMPL, once per process (every smoothing value's job reuses it)."""
    from physmodpo_core.data.deepmimic import import_deepmimic

    (m, _), = import_deepmimic([path])
    return m.replace(meta={**m.meta, "content": f"deepmimic-{m.meta.get('content', '?')}"})


def _work(job):
    source, emb_name, smooth, seconds, split = job
    from physmodpo_core import get_registry
    from physmodpo_plugins.trackers.mujoco_wbc import WBCParams, reference_wrench_residual

    m = _clip(source, split)
    if seconds > 0:
        m = m.slice(0, min(m.n_frames, int(seconds * m.fps) + 1))
    emb = get_registry().create("embodiment", emb_name, {})
    ref = emb.retarget(m) if emb_name != "smpl" else m
    r = reference_wrench_residual(emb, ref, WBCParams(smooth_s=smooth))
    bad = (r[:, 0] > 0.10) | (r[:, 1] > 0.05)
    return str(m.meta.get("content", "?")), smooth, float(bad.mean()), float(r[:, 1].mean()), len(r)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--embodiment", default="smpl")
    ap.add_argument("--split", default="test")
    ap.add_argument("--smooth", default="0.03", help="comma-separated reference smoothing (smooth_s), seconds")
    ap.add_argument("--only", default="", help="comma-separated content labels (substring match)")
    ap.add_argument("--seconds", type=float, default=0.0, help="only the first seconds of each clip")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--deepmimic", action="store_true", help="also PyBullet's non-acrobatic DeepMimic clips")
    args = ap.parse_args(argv)
    try:
        smooths = [float(s) for s in args.smooth.split(",") if s]
    except ValueError:
        raise SystemExit(f"--smooth expects comma-separated numbers, got {args.smooth!r}") from None
    if not smooths or min(smooths) < 0:
        raise SystemExit("--smooth needs at least one value >= 0")
    from physmodpo_core.data.dataset import load_default

    clips = load_default(args.split)
    only = [s for s in args.only.split(",") if s]
    sources: list = wanted_clips(clips, only)
    if args.deepmimic:
        from physmodpo_core.data.deepmimic import pybullet_motion_files

        sources += [str(p) for p in pybullet_motion_files()
                    if wanted("deepmimic-" + p.stem[len("humanoid3d_"):], only)]
    jobs = [(i, args.embodiment, s, args.seconds, args.split) for s in smooths for i in sources]
    rows = run_jobs(_work, jobs, args.jobs)
    table = collections.defaultdict(list)
    for content, s, bad, moment, n in rows:
        table[(content, s)].append((bad, moment, n))
    head = f"{'content':<22} {'clips':>5}" + "".join(f"  infeasible@{s:<5} moment cm" for s in smooths)
    print(head)
    for content in sorted({c for c, _ in table}) + ["ALL"]:
        cells, n_clips = [], 0
        for s in smooths:
            g = [v for (c, s2), vs in table.items() if s2 == s and (content == "ALL" or c == content) for v in vs]
            n_clips = len(g)
            w = np.array([x[2] for x in g], float)
            cells.append(f"  {np.average([x[0] for x in g], weights=w):>16.3f} {100 * np.average([x[1] for x in g], weights=w):>9.2f}")
        print(f"{content:<22} {n_clips:>5}" + "".join(cells))
    return 0


if __name__ == "__main__":
    sys.exit(main())
