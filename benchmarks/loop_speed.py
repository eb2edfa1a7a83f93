"""Speed of the PhysMoDPO loop, measured in one run (one process; set OMP_NUM_THREADS for threads).

    python benchmarks/loop_speed.py                          # omnicontrol, 8 prompts x K=4, 20 DDIM steps
    python benchmarks/loop_speed.py --generator motionstreamer --train-params head
    python benchmarks/loop_speed.py --run runs/quickstart    # also: where a finished run's wall time went

Prints three tables:

1. sampling: candidate motions per second (and per second of motion) for a batch of
   conditions, at the given DDIM steps;
2. one optimiser step of DPO (model and frozen reference, winner and loser) against one
   plain SFT step (the model on the winner only) on the same batch of pairs, and their ratio
   (the natural cost is 2 to 3x);
3. with ``--run``: the share of each round's wall time spent sampling, tracking, scoring and
   training (from the run's ``summary.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _table(rows: list[list], head: list[str]) -> str:
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    line = lambda r: "| " + " | ".join(str(x).rjust(n) for x, n in zip(r, w)) + " |"
    return "\n".join([line(head), "|" + "|".join("-" * (n + 2) for n in w) + "|"] + [line(r) for r in rows])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generator", default="omnicontrol")
    ap.add_argument("--prompts", type=int, default=8)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--batch", type=int, default=8, help="pairs per optimiser step")
    ap.add_argument("--steps", type=int, default=5, help="optimiser steps timed per variant")
    ap.add_argument("--train-params", default="all")
    ap.add_argument("--density", type=float, default=0.25, help="control density (0 = text only)")
    ap.add_argument("--run", type=Path, default=None, help="a run directory to break down by stage")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    from physmodpo_core.control import make_conditions
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.dpo import train_dpo
    from physmodpo_core.registry import get_registry
    from physmodpo_core.spec import TrainingSettings
    from physmodpo_core.types import PreferencePair, RewardScores

    reg = get_registry()
    gen = reg.create("generator", args.generator, {})
    clips = load_default("train")[: args.prompts]
    conds = make_conditions(clips, density=args.density, max_frames=args.frames, seed=0)

    # 1. sampling
    gen.set_training(False)
    t0 = time.perf_counter()
    cands = gen.sample(conds, args.k, seed=0)
    dt = time.perf_counter() - t0
    n = sum(len(c) for c in cands)
    secs = sum(m.duration for row in cands for m in row)
    print(f"\nsampling: {args.generator}, {len(conds)} prompts x K={args.k}, {args.frames} frames max, "
          f"control density {args.density}, {torch.get_num_threads()} thread(s)")
    print(_table([[n, f"{dt:.1f}", f"{n / dt:.2f}", f"{secs / dt:.2f}"]],
                 ["candidates", "wall s", "candidates / s", "motion s / wall s"]))

    # 2. DPO step against SFT step on the same pairs
    pairs = [PreferencePair(c, row[0], row[1], RewardScores({"r": 1.0}), RewardScores({"r": 0.0}), 1.0)
             for c, row in zip(conds, cands)]
    base = TrainingSettings(batch_size=args.batch, steps=args.steps, warmup_steps=0, train_params=args.train_params)
    gen.snapshot_reference()
    timings = {}
    for label, settings in (("sft", replace(base, dpo_weight=0.0)), ("dpo", base)):
        train_dpo(gen, pairs, replace(settings, steps=1), seed=1, progress=False)  # warm-up
        t0 = time.perf_counter()
        train_dpo(gen, pairs, settings, seed=2, progress=False)
        timings[label] = (time.perf_counter() - t0) / args.steps
    print(f"\none optimiser step, batch {args.batch} pairs, parameters {args.train_params!r}")
    print(_table([["SFT (winner, model only)", f"{timings['sft'] * 1000:.0f}", "1.00"],
                  ["DPO (+ reference, winner and loser)", f"{timings['dpo'] * 1000:.0f}",
                   f"{timings['dpo'] / timings['sft']:.2f}"]], ["step", "ms", "ratio to SFT"]))

    # 3. a finished run's wall time per stage
    if args.run is not None:
        p = args.run / "summary.json"
        if not p.exists():
            print(f"error: {p}: no summary (run physmodpo run first)", file=sys.stderr)
            return 2
        rounds = json.loads(p.read_text())["rounds"]
        stages = ("sampling", "tracking", "scoring", "training", "training_sft")
        rows = []
        for r in rounds:
            s = r.get("seconds", {})
            tot = sum(s.get(k, 0.0) for k in stages) or 1.0
            rows.append([r["round"], f"{tot:.0f}"] + [f"{100 * s.get(k, 0.0) / tot:.0f}%" for k in stages])
        print(f"\nwall time per round in {args.run} (as recorded when the stage ran)")
        print(_table(rows, ["round", "total s", *stages]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
