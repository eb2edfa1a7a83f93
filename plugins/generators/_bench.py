"""Speed and control-error figures of the shipped omnicontrol checkpoint (prints a table).

    OMP_NUM_THREADS=1 python -m physmodpo_plugins.generators._bench [--speed] [--control] [--steps 50]

``--speed``: candidate motions per second for 8 test conditions (120 frames, cross control,
density 0.25) x K = 4, at 20 and 50 DDIM steps, with and without spatial guidance.
``--control``: mean control error (m) on the whole test split (cross, density 0.25, up to 196
frames, one candidate each) with and without guidance, and the mean jerk of the samples.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _gen(**kw):
    from .omnicontrol import OmniControl, OmniControlParams

    return OmniControl(OmniControlParams(**kw))


def speed(k: int = 4, n: int = 8, frames: int = 120) -> list[dict]:
    from physmodpo_core.control import make_conditions
    from physmodpo_core.data.dataset import load_default

    conds = make_conditions(load_default("test")[:n], density=0.25, max_frames=frames, seed=0)
    rows = []
    for steps in (20, 50):
        for guided in (False, True):
            gen = _gen(sample_steps=steps, **({} if guided else {"control_scale": 0.0}))
            gen.sample(conds[:1], 1, 0)  # warm-up (text encoder, allocations)
            t0 = time.perf_counter()
            gen.sample(conds, k, 0)
            dt = time.perf_counter() - t0
            rows.append({"steps": steps, "guidance": guided, "seconds": round(dt, 2),
                         "motions_per_s": round(n * k / dt, 3)})
            print(rows[-1], flush=True)
    return rows


def control(steps: int = 50, seed: int = 0) -> dict:
    from physmodpo_core.control import control_error, make_conditions
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.metrics import jerk

    clips = load_default("test")
    conds = make_conditions(clips, density=0.25, max_frames=196, seed=seed)
    out = {}
    for guided in (False, True):
        gen = _gen(sample_steps=steps, **({} if guided else {"control_scale": 0.0}))
        errs, jerks = [], []
        t0 = time.perf_counter()
        for i in range(0, len(conds), 11):
            batch = conds[i:i + 11]
            for row, c in zip(gen.sample(batch, 1, seed), batch):
                errs.append(control_error(row[0], c))
                jerks.append(jerk(row[0].positions, row[0].fps))
        out["guided" if guided else "unguided"] = {"control_error_m": round(float(np.mean(errs)), 4),
                                                   "jerk": round(float(np.mean(jerks)), 1),
                                                   "seconds": round(time.perf_counter() - t0, 1)}
        print(out, flush=True)
    real = [jerk(m.positions[:c.n_frames], m.fps) for m, c in zip(clips, conds)]
    out["real_jerk"] = round(float(np.mean(real)), 1)
    print(out, flush=True)
    return out


def main() -> None:
    import torch

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--control", action="store_true")
    ap.add_argument("--steps", type=int, default=50)
    a = ap.parse_args()
    torch.set_num_threads(1)
    if a.speed or not a.control:
        speed()
    if a.control or not a.speed:
        control(a.steps)


if __name__ == "__main__":
    main()
