"""Streaming text-to-motion speed and the cost of head-only post-training, measured in one run.

    python benchmarks/streaming.py                      # motionstreamer, one core
    python benchmarks/streaming.py --frames 300 --steps 25,50

Prints two tables:

1. streaming: latency to the first decoded frame, frames per second and the ratio to real time
   (30 fps) for a stream with a text switch half-way, per DDIM step count of the head;
2. one Diffusion-DPO step (model and frozen reference, winner and loser, plus SFT) with only the
   diffusion head trainable against the same step with every parameter trainable, on the same
   batch of pairs, and their ratio.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _table(rows, head):
    w = [max(len(str(x)) for x in col) for col in zip(head, *rows)]
    line = lambda r: "| " + " | ".join(str(x).rjust(n) for x, n in zip(r, w)) + " |"
    return "\n".join([line(head), "|" + "|".join("-" * (n + 2) for n in w) + "|"] + [line(r) for r in rows])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--steps", default="10,25,50", help="DDIM steps per latent to compare")
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--train-steps", type=int, default=5)
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.dpo import train_dpo
    from physmodpo_core.registry import get_registry
    from physmodpo_core.spec import TrainingSettings
    from physmodpo_core.text import encode_texts
    from physmodpo_core.types import Condition, PreferencePair, RewardScores

    gen = get_registry().create("generator", "motionstreamer", {})
    gen.set_training(False)
    texts = ("a person walks forward", "a person waves the right hand")
    encode_texts(list(texts))  # the sentence encoder's start-up is not the stream's latency
    rows = []
    for steps in [int(s) for s in args.steps.split(",")]:
        t0 = time.perf_counter()
        first, n = None, 0
        for chunk in gen.stream(texts[0], 0, n_frames=args.frames, new_text=texts[1], new_text_at=args.frames // 2,
                                sample_steps=steps):
            first = time.perf_counter() - t0 if first is None else first
            n += chunk.n_frames
        dt = time.perf_counter() - t0
        rows.append([steps, n, f"{first * 1000:.0f}", f"{n / dt:.0f}", f"{n / dt / 30:.1f}x"])
    print(f"\nstreaming {args.frames} frames with a text switch at frame {args.frames // 2}, "
          f"{torch.get_num_threads()} thread(s)")
    print(_table(rows, ["DDIM steps", "frames", "first frame ms", "frames / s", "x real time"]))

    clips = load_default("train")[: args.batch]
    conds = [Condition(str(m.meta.get("captions", [m.name])[0]), min(m.n_frames, 120), id=m.name) for m in clips]
    cands = gen.sample(conds, 2, seed=0)
    pairs = [PreferencePair(c, r[0], r[1], RewardScores({"r": 1.0}), RewardScores({"r": 0.0}), 1.0)
             for c, r in zip(conds, cands)]
    base = TrainingSettings(batch_size=args.batch, steps=args.train_steps, warmup_steps=0, lr=1e-6)
    times = {}
    for group in ("head", "all"):
        s = replace(base, train_params=group)
        train_dpo(gen, pairs, replace(s, steps=1), seed=1, progress=False)
        t0 = time.perf_counter()
        train_dpo(gen, pairs, s, seed=2, progress=False)
        times[group] = (time.perf_counter() - t0) / args.train_steps
    print(f"\none DPO + SFT step, batch {args.batch} pairs")
    print(_table([["head only", f"{times['head'] * 1000:.0f}", "1.00"],
                  ["all parameters", f"{times['all'] * 1000:.0f}", f"{times['all'] / times['head']:.2f}"]],
                 ["trainable", "ms", "ratio to head-only"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
