"""Training ``motionstreamer`` from scratch: Two-Forward diffusion loss plus the end-of-motion flag.

Data: every train clip is canonicalised (frame 0 above the origin, facing +X) and encoded by
the frozen TAE once. A clip longer than ``max_frames`` also gets crops that start every 64
frames, each canonicalised on its own first frame and encoded, so that every training
sequence starts above the origin as sampling does. Each step draws ``batch_size`` clips
uniformly (one random crop of a long clip), a random caption per clip (blank, i.e. the
"no text" token, for ``text_drop`` of them), pads the latent sequences and computes:

* Two-Forward: pass 1 (no gradients, teacher-forced) predicts every latent with a short
  DDIM run of the head; a share ``s(step)`` of the input latents is replaced by those
  predictions, ``s`` rising linearly from 0 to ``two_forward_share`` over the first 60%
  of the steps (the share of ground truth the model sees decays); pass 2 over the mixed
  inputs gives the transformer outputs ``h``;
* the head's x0 loss on the ground-truth latents, ``head_repeats`` noise draws per latent
  (the head is cheap next to the transformer);
* the stop flag: binary cross-entropy of the stop logit after each latent, target 1 after
  the clip's last latent (only sequences that reach the clip's end have one), weight 0.1.

AdamW, linear warm-up then cosine decay to 10%, gradient clipping. The model is saved
atomically every ``checkpoint_every`` steps and at the end; ``resume`` reloads the
checkpoint at ``out`` and runs the remaining steps (the optimiser starts afresh).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._train import PretrainSettings

__all__ = ["MSTrainSettings", "pretrain", "prepare"]


@dataclass(frozen=True)
class MSTrainSettings(PretrainSettings):
    """:class:`._train.PretrainSettings` with motionstreamer's defaults (``min_frames`` is unused:
    crops are drawn from whole clips up to ``max_frames``)."""

    steps: int = 2400
    lr: float = 5e-4
    min_frames: int = 8
    max_frames: int = 256

    def __post_init__(self):
        if self.max_frames < 8:
            raise ValueError(f"max_frames >= 8 is required, got {self.max_frames}")
        super().__post_init__()


def prepare(gen, motions, max_frames: int) -> list[dict]:
    """Per clip: a list of standardised latent crops (L, 16) with an "ends the clip" flag, and caption embeddings."""
    import torch

    from physmodpo_core.evaluator import canonicalize
    from physmodpo_core.representation import encode
    from physmodpo_core.text import encode_texts

    gen._ensure_statistics(motions)  # an untrained model standardises latents with its training clips
    tae = gen.tae
    max_lat = max(2, min(gen.params.max_latents, max_frames // 4))
    clips = []
    for m in motions:
        if abs(m.fps - 30.0) > 1e-6:
            m = m.resample(30.0)
        raw = encode(m)
        caps = [str(c) for c in (m.meta.get("captions") or []) if str(c).strip()] or [m.name or "a person moves"]
        t = raw.shape[0]
        starts = [0] if t <= max_lat * 4 else list(range(0, t - max_lat * 4 + 1, 64)) + [t - max_lat * 4]
        crops = []
        for s in sorted(set(starts)):
            f = canonicalize(raw[s:s + max_lat * 4]).astype(np.float32)
            z, _ = tae.latents_from_features([f])
            crops.append(((z[0] - gen.latent_mean) / gen.latent_std, s + f.shape[0] >= t))
        clips.append({"crops": crops, "text": torch.from_numpy(encode_texts(caps))})
    return clips


def _lr(step: int, steps: int, lr: float, warmup: int) -> float:
    w = min(1.0, (step + 1) / warmup) if warmup > 0 else 1.0
    return lr * w * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, step / max(1, steps)))))


def pretrain(gen, motions, settings, out: str, *, resume: bool = False, progress: bool = True) -> dict:
    import torch
    import torch.nn.functional as F
    from tqdm.auto import tqdm

    steps = int(settings.steps)
    bs = int(settings.batch_size)
    max_frames = int(getattr(settings, "max_frames", 480))
    ckpt_every = int(getattr(settings, "checkpoint_every", 200))
    max_seconds = float(getattr(settings, "max_seconds", 0.0))
    seed = int(getattr(settings, "seed", 0))
    motions = list(motions)
    if not motions:
        raise ValueError("motionstreamer pretrain: no motions")
    start_step = 0
    if resume:
        gen.load(out)
        start_step = int(gen.training_info.get("steps", 0))
    p = gen.params
    torch.manual_seed(seed + start_step)
    rng = np.random.default_rng([seed, start_step])
    t0 = time.perf_counter()
    clips = prepare(gen, motions, max_frames)
    model = gen.model
    params = gen.trainable_parameters("all")
    opt = torch.optim.AdamW(params, lr=settings.lr, weight_decay=float(getattr(settings, "weight_decay", 0.01)))
    model.train()
    history: list[dict] = []
    ema = None
    done = start_step
    bar = tqdm(range(start_step, steps), desc="train motionstreamer", disable=not progress)
    for step in bar:
        lr = _lr(step, steps, settings.lr, int(settings.warmup_steps))
        for g in opt.param_groups:
            g["lr"] = lr
        share = p.two_forward_share * min(1.0, step / max(1.0, 0.6 * steps))
        idx = rng.integers(0, len(clips), size=bs)
        seqs, ends, texts = [], [], []
        for i in idx:
            c = clips[int(i)]
            z, end = c["crops"][int(rng.integers(0, len(c["crops"])))]
            seqs.append(z)
            ends.append(end)
            texts.append(c["text"][int(rng.integers(0, c["text"].shape[0]))])
        n = max(s.shape[0] for s in seqs)
        z = torch.zeros(bs, n, 16)
        valid = torch.zeros(bs, n, dtype=torch.bool)
        for i, s in enumerate(seqs):
            z[i, :s.shape[0]] = s
            valid[i, :s.shape[0]] = True
        lens = valid.sum(1)
        text = torch.stack(texts)
        keep = torch.from_numpy((rng.random(bs) >= p.text_drop).astype(np.float32))
        z_in = gen._two_forward_inputs(model, text, keep, z, share)
        h_all = model.transformer(text, keep, z_in)  # (B, n+1, W)
        h = h_all[:, :n]
        r = p.head_repeats
        hr = h[:, :, None].expand(-1, -1, r, -1)
        zr = z[:, :, None].expand(-1, -1, r, -1)
        t = torch.randint(0, gen.schedule.n, (bs, n, r))
        noise = torch.randn(bs, n, r, 16)
        pred = model.head(gen.schedule.q_sample(zr, t, noise), t, hr)
        v = valid.float()
        diff = (((pred - zr) ** 2).mean((-1, -2)) * v).sum() / v.sum()
        # stop flag: logits after latents 0..n-1 (positions 1..n of h_all); target 1 after the last one
        logits = model.transformer.stop(h_all[:, 1:]).squeeze(-1)
        pos = torch.arange(n)[None]
        target = ((pos == (lens[:, None] - 1)) & torch.tensor(ends)[:, None]).float()
        stop = F.binary_cross_entropy_with_logits(logits, target, weight=v, pos_weight=torch.tensor(4.0),
                                                  reduction="sum") / v.sum()
        loss = diff + 0.1 * stop
        if not torch.isfinite(loss):
            raise ValueError(f"motionstreamer pretrain: the loss became non-finite at step {step}; lower the lr")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = float(torch.nn.utils.clip_grad_norm_(params, float(getattr(settings, "grad_clip", 1.0))))
        opt.step()
        done = step + 1
        d = float(diff.detach())
        ema = d if ema is None else 0.98 * ema + 0.02 * d
        if step % 10 == 0 or done == steps:
            history.append({"step": step, "loss": float(loss.detach()), "diffusion": d, "stop": float(stop.detach()),
                            "share": share, "lr": lr, "grad_norm": gn})
            bar.set_postfix(diff=f"{ema:.4f}", stop=f"{history[-1]['stop']:.3f}")
        timed_out = max_seconds > 0 and time.perf_counter() - t0 > max_seconds
        if done % ckpt_every == 0 or done == steps or timed_out:
            _save(gen, out, done, steps, settings, t0, ema, history)
        if timed_out:
            break
    bar.close()
    model.eval()
    seconds = time.perf_counter() - t0
    _save(gen, out, done, steps, settings, t0, ema, history)
    return {"steps": done, "planned_steps": steps, "seconds": seconds, "final_loss": ema if ema is not None else float("nan"),
            "history": history, "path": str(out)}


def _save(gen, out, done, steps, settings, t0, ema, history) -> None:
    prev = float(gen.training_info.get("seconds", 0.0)) if gen.training_info.get("steps") else 0.0
    gen.training_info = {"steps": done, "planned_steps": steps, "seconds": round(time.perf_counter() - t0, 1),
                         "previous_seconds": prev, "final_loss": ema, "batch_size": int(settings.batch_size),
                         "lr": float(settings.lr), "seed": int(getattr(settings, "seed", 0)),
                         "max_frames": int(getattr(settings, "max_frames", 480)),
                         "history_tail": history[-3:]}
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    gen.save(str(out))
