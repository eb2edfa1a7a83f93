"""How physical a generator's samples are, before and after tracking.

    python benchmarks/generator_physics.py                                   # omnicontrol, shipped checkpoint
    python benchmarks/generator_physics.py --set control_scale=0 --set guidance_smooth=2
    python benchmarks/generator_physics.py --generator motionstreamer --density 0

Draws K candidates for N spatial-control conditions made from test clips (first 4 s, density
0.25 unless ``--density``), then prints one table row: seconds per candidate, jerk and foot
skating of the samples (m/s^3 and ratio, before tracking), control error (before tracking),
the share of candidates that ``mujoco-wbc`` tracks to the end and the share of conditions with at
least one such candidate (what the loop needs to build a pair). The real clips' own jerk and
skating come first, for scale.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from quick_eval import parse_sets  # noqa: E402 (benchmarks/ is on the path when a script there runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generator", default="omnicontrol")
    ap.add_argument("--set", action="append", default=[], help="generator param key=value (repeatable)")
    ap.add_argument("--conditions", type=int, default=16)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--density", type=float, default=0.25)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    params = parse_sets(args.set)
    if args.conditions < 1 or args.k < 1 or args.seconds <= 0:
        raise SystemExit("--conditions and --k must be >= 1 and --seconds > 0")

    import torch

    torch.set_num_threads(1)
    from physmodpo_core import get_registry
    from physmodpo_core.control import control_error, make_conditions
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.metrics import foot_skating_ratio, jerk

    reg = get_registry()
    clips = load_default("test")
    idx = np.random.default_rng(args.seed).choice(len(clips), min(args.conditions, len(clips)), replace=False)
    n = int(round(args.seconds * 30))
    real = [clips[i].slice(0, min(clips[i].n_frames, n)) for i in idx]
    conds = make_conditions(real, density=args.density, max_frames=n, seed=args.seed)
    feet = [real[0].skeleton.index(j) for j in ("left_foot", "right_foot")]
    print(f"real clips: jerk {np.mean([jerk(m.positions, m.fps) for m in real]):.0f}, "
          f"skate {np.mean([foot_skating_ratio(m.positions, m.fps, feet) for m in real]):.3f}")
    gen = reg.create("generator", args.generator, params)
    emb = reg.create("embodiment", "smpl", {})
    tracker = reg.create("tracker", "mujoco-wbc", {})
    t0 = time.perf_counter()
    out = gen.sample(conds, args.k, seed=args.seed)
    per = (time.perf_counter() - t0) / (len(conds) * args.k)
    flat = [m for row in out for m in row]
    ok = np.array([tracker.track(m, emb).success for m in flat]).reshape(len(conds), args.k)
    ctrl = [control_error(m, c) for row, c in zip(out, conds) for m in row]
    ctrl_cm = f"{100 * np.nanmean(ctrl):.1f}" if args.density > 0 else "-"
    print("| generator, params | s / candidate | Jerk | Skate | control err cm | tracker success | conditions with one |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    label = args.generator + (" " + " ".join(args.set) if args.set else "")
    print(f"| {label} | {per:.2f} | {np.mean([jerk(m.positions, m.fps) for m in flat]):.0f} "
          f"| {np.mean([foot_skating_ratio(m.positions, m.fps, feet) for m in flat]):.3f} | {ctrl_cm} "
          f"| {ok.mean():.3f} | {ok.any(1).mean():.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
