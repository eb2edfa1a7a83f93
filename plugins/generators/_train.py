"""Training the ``omnicontrol`` generator from scratch ("cross" setting).

Per step: one window length L drawn uniformly from [min_frames, max_frames] (one length
per batch, so little padding is wasted; clips shorter than L are padded), clips drawn in
proportion to their length, each window translated so that its first pelvis position is
above the origin (clips start there; spatial targets stay in world coordinates), a random
caption per clip (text dropped for ``text_drop`` of the samples), a cross-training mask per
sample (:func:`physmodpo_core.control.sample_training_mask`) and the x0 loss of
:meth:`OmniControl.denoising_error` on the noised window, plus, weighted by the generator's
``w_fk``/``w_vel``/``w_foot`` params, MDM's geometric losses on the FK of the predicted x0
(:func:`geometric_losses`). AdamW, linear warm-up and cosine
decay, gradient clipping; the model, and the optimiser state for ``--resume``, are saved
atomically every ``checkpoint_every`` steps.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PretrainSettings", "prepare_clips", "fit_statistics", "pretrain", "resume_path"]


@dataclass(frozen=True)
class PretrainSettings:
    steps: int = 3000
    batch_size: int = 16
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    grad_clip: float = 1.0
    min_frames: int = 40
    max_frames: int = 196
    checkpoint_every: int = 200
    max_seconds: float = 0.0  #: stop (and save) after this long; 0 = no limit
    seed: int = 0

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 1 or self.lr <= 0 or self.warmup_steps < 0:
            raise ValueError("steps >= 1, batch_size >= 1, lr > 0 and warmup_steps >= 0 are required")
        if not 1 <= self.min_frames <= self.max_frames:
            raise ValueError(f"need 1 <= min_frames <= max_frames, got {self.min_frames} and {self.max_frames}")
        if self.checkpoint_every < 1 or self.max_seconds < 0 or self.grad_clip <= 0:
            raise ValueError("checkpoint_every >= 1, max_seconds >= 0 and grad_clip > 0 are required")


def prepare_clips(motions, encode_text: bool = True) -> list[dict]:
    """Features, positions and caption embeddings of each clip (positions relative to the clip start)."""
    from physmodpo_core.representation import encode
    from physmodpo_core.types import CANONICAL_FPS

    clips = []
    for m in motions:
        if abs(m.fps - CANONICAL_FPS) > 1e-6:
            m = m.resample(CANONICAL_FPS)
        caps = [str(c) for c in (m.meta.get("captions") or []) if str(c).strip()] or [m.name or "a person moves"]
        clips.append({"features": encode(m), "positions": m.positions.astype(np.float32), "captions": caps})
    if encode_text:
        from physmodpo_core.text import encode_texts

        for c in clips:
            c["text"] = encode_texts(c["captions"])
    return clips


def _canonical(features: np.ndarray, positions: np.ndarray):
    """Translate a window so that its first pelvis position is above the origin."""
    off = features[0, 0:2].copy()
    f = features.copy()
    f[:, 0:2] -= off
    p = positions.copy()
    p[..., 0:2] -= off
    return f, p


def fit_statistics(clips: list[dict]):
    """(Normalizer, hint mean (24, 3), hint std (24, 3)) over the clips, each started at the origin."""
    from physmodpo_core.representation import Normalizer

    fs, ps = zip(*(_canonical(c["features"], c["positions"]) for c in clips))
    norm = Normalizer.fit(list(fs))
    p = np.concatenate(ps, 0)
    return norm, p.mean(0).astype(np.float32), np.maximum(p.std(0), 0.05).astype(np.float32)


def _batch(gen, clips, weights, rng, s: PretrainSettings):
    import torch

    from physmodpo_core.control import sample_training_mask

    p = gen.params
    n = int(rng.integers(s.min_frames, s.max_frames + 1))
    b = s.batch_size
    idx = rng.choice(len(clips), size=b, p=weights)
    d = clips[0]["features"].shape[1]
    x0 = np.zeros((b, n, d), np.float32)
    valid = np.zeros((b, n), bool)
    targets = np.zeros((b, n, 24, 3), np.float32)
    mask = np.zeros((b, n, 24), np.float32)
    text = np.zeros((b, clips[0]["text"].shape[1]), np.float32)
    for i, ci in enumerate(idx):
        c = clips[ci]
        length = c["features"].shape[0]
        start = int(rng.integers(0, length - n + 1)) if length > n else 0
        f, pos = _canonical(c["features"][start:start + n], c["positions"][start:start + n])
        m = f.shape[0]
        x0[i, :m] = gen.normalizer.normalize(f)
        valid[i, :m] = True
        targets[i, :m] = pos
        mask[i, :m] = sample_training_mask(m, rng, p_none=p.p_no_control)
        text[i] = c["text"][int(rng.integers(len(c["captions"])))]
    keep = (rng.random(b) >= p.text_drop).astype(np.float32)
    x0, valid, targets, mask = map(torch.from_numpy, (x0, valid, targets, mask))
    hint = gen.hint_from(targets, mask)
    has_control = (mask.sum((1, 2)) > 0).float()
    return x0, valid, torch.from_numpy(text), torch.from_numpy(keep), hint, has_control, targets


def geometric_losses(gen, pred, x0, valid, positions) -> dict:
    """MDM's geometric losses on the FK of the predicted x0 (each a mean over valid frames).

    ``fk``: squared joint-position error (m^2) against the data's positions; ``vel``: squared
    error of the joint velocities ((m/s)^2); ``foot``: squared speed of the contact joints
    (ankles and feet) on the frames where the data has them planted ((m/s)^2) -- the term that
    stops a model from sliding its feet, which the x0 error on rotations hardly sees.
    """
    from physmodpo_core.representation import CONTACT_JOINTS, LAYOUT, positions_t

    mean, std, _, _ = gen._stats_t()
    raw = pred * std + mean
    pos = positions_t(raw, gen.skeleton)  # (B, T, 24, 3)
    v = valid.float()
    n = v.sum().clamp_min(1.0)
    fk = (((pos - positions) ** 2).sum(-1).mean(-1) * v).sum() / n
    both = (v[:, 1:] * v[:, :-1])
    fps = gen.fps
    vel_p = (pos[:, 1:] - pos[:, :-1]) * fps
    vel_d = (positions[:, 1:] - positions[:, :-1]) * fps
    nv = both.sum().clamp_min(1.0)
    vel = (((vel_p - vel_d) ** 2).sum(-1).mean(-1) * both).sum() / nv
    cj = [gen.skeleton.index(j) for j in CONTACT_JOINTS]
    contact = (x0 * std + mean)[..., LAYOUT["contacts"]][:, :-1] > 0.5  # (B, T-1, 4) the data's flags
    w = contact.float() * both[..., None]
    foot = ((vel_p[:, :, cj] ** 2).sum(-1) * w).sum() / w.sum().clamp_min(1.0)
    return {"fk": fk, "vel": vel, "foot": foot}


def loss_on_batch(gen, batch, t, noise, parts: dict | None = None):
    """Mean over the batch of the per-sample x0 error on valid frames and features, plus the
    geometric losses the generator's ``w_fk``, ``w_vel`` and ``w_foot`` weigh (0 = off).
    ``parts``, when given, receives each term's value."""
    x0, valid, text, keep, hint, has_control, positions = batch
    x_t = gen.schedule.q_sample(x0, t, noise)
    if not bool(has_control.any()):
        hint = has_control = None
    pred = gen.denoise(gen.model, x_t, t, text, keep, valid, hint, has_control)
    v = valid.float()[..., None]
    loss = (((pred - x0) ** 2 * v).sum((1, 2)) / (v.sum((1, 2)) * x0.shape[-1])).mean()
    if parts is not None:
        parts["x0"] = float(loss.detach())
    p = gen.params
    weights = {"fk": p.w_fk, "vel": p.w_vel, "foot": p.w_foot}
    if any(w > 0 for w in weights.values()):
        geo = geometric_losses(gen, pred, x0, valid, positions)
        for k, w in weights.items():
            if parts is not None:
                parts[k] = float(geo[k].detach())
            if w > 0:
                loss = loss + w * geo[k]
    return loss


def resume_path(out: str | os.PathLike) -> Path:
    """Where the optimiser state for ``--resume`` lives (beside the checkpoint, not a .safetensors name)."""
    from .omnicontrol import _weights_path

    w = _weights_path(out)
    return w.with_name(w.name + ".resume")


def _save_resume(path: Path, opt, step: int, record: dict) -> None:
    import torch
    from safetensors.torch import save_file

    from physmodpo_core.npzio import atomic_write

    tensors = {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            tensors[f"{i}.{k}"] = (v if torch.is_tensor(v) else torch.tensor(v)).detach().clone().contiguous()
    meta = {"step": str(step), "record": json.dumps(record)}
    atomic_write(path, lambda tmp: save_file(tensors, tmp, metadata=meta))


def _load_resume(path: Path, opt) -> tuple[int, dict]:
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata()
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        state = opt.state_dict()
        new_state: dict = {}
        for key, v in tensors.items():
            i, k = key.split(".", 1)
            new_state.setdefault(int(i), {})[k] = v
        state["state"] = new_state
        opt.load_state_dict(state)
        return int(meta["step"]), json.loads(meta["record"])
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"{path}: unreadable resume state ({type(e).__name__}); delete it or run without --resume") from None


def pretrain(gen, motions, settings: PretrainSettings, out: str, *, resume: bool = False,
             progress: bool = True, log=None) -> dict:
    """Train ``gen`` (its current weights; usually ``checkpoint: none``) and save it to ``out``.

    Returns the training record that also goes into the checkpoint's JSON config.
    """
    import torch
    from tqdm import tqdm

    s = settings
    motions = list(motions)
    if not motions:
        raise ValueError("no training motions")
    t_start = time.perf_counter()
    clips = prepare_clips(motions)
    if gen.normalizer is None or not resume:
        gen.set_statistics(*fit_statistics(clips))
    lengths = np.array([c["features"].shape[0] for c in clips], np.float64)
    weights = lengths / lengths.sum()
    opt = torch.optim.AdamW(gen.model.parameters(), lr=s.lr, weight_decay=s.weight_decay)
    step, record = 0, {}
    rpath = resume_path(out)
    if resume and rpath.is_file():
        gen.load(out)
        gen.model.train(True)
        opt = torch.optim.AdamW(gen.model.parameters(), lr=s.lr, weight_decay=s.weight_decay)
        step, record = _load_resume(rpath, opt)
    prev_seconds = float(record.get("seconds", 0.0))

    def lr_at(k: int) -> float:
        if k < s.warmup_steps:
            return s.lr * (k + 1) / s.warmup_steps
        u = (k - s.warmup_steps) / max(1, s.steps - s.warmup_steps)
        return s.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(1.0, u))))

    gen.model.train(True)
    ema = float(record.get("final_loss", np.nan))
    bar = tqdm(total=s.steps, initial=step, desc="train omnicontrol", disable=not progress, dynamic_ncols=True)
    t_loop = time.perf_counter()
    stopped_early = False

    def save(final: bool):
        elapsed = prev_seconds + time.perf_counter() - t_loop
        rec = {"steps": step, "planned_steps": s.steps, "seconds": round(elapsed, 1),
               "final_loss": round(ema, 5), "batch_size": s.batch_size, "lr": s.lr,
               "weight_decay": s.weight_decay, "warmup_steps": s.warmup_steps,
               "window_frames": [s.min_frames, s.max_frames], "clips": len(clips),
               "frames": int(lengths.sum()), "text_drop": gen.params.text_drop,
               "p_no_control": gen.params.p_no_control, "threads": torch.get_num_threads(),
               "seed": s.seed, "complete": bool(final and step >= s.steps),
               "w_fk": gen.params.w_fk, "w_vel": gen.params.w_vel, "w_foot": gen.params.w_foot}
        if "init" in record:
            rec["init"] = record["init"]
        gen.training_info = rec
        was = gen.model.training
        gen.save(out)
        gen.model.train(was)
        if step < s.steps:
            _save_resume(rpath, opt, step, rec)
        elif rpath.exists():
            rpath.unlink()
        return rec

    if not resume and gen.training_info:
        # fine-tuning a trained checkpoint: its own training record is kept, so the total cost stays on file
        record = {"init": dict(gen.training_info)}
    rec = record
    try:
        while step < s.steps:
            rng = np.random.default_rng([s.seed, step])
            g = torch.Generator().manual_seed(int(rng.integers(2**31)))
            batch = _batch(gen, clips, weights, rng, s)
            t = torch.randint(0, gen.schedule.n, (s.batch_size,), generator=g)
            noise = torch.randn(batch[0].shape, generator=g)
            for group in opt.param_groups:
                group["lr"] = lr_at(step)
            parts: dict = {}
            loss = loss_on_batch(gen, batch, t, noise, parts)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(gen.model.parameters(), s.grad_clip)
            opt.step()
            value = float(loss.detach())
            ema = value if not np.isfinite(ema) else 0.98 * ema + 0.02 * value
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{ema:.4f}")
            if log is not None and step % 50 == 0:
                terms = " ".join(f"{k} {v:.4f}" for k, v in parts.items())
                log(f"step {step} loss {ema:.4f} ({terms}) elapsed {time.perf_counter() - t_start:.0f}s")
            if step % s.checkpoint_every == 0 and step < s.steps:
                rec = save(False)
            if s.max_seconds and time.perf_counter() - t_loop > s.max_seconds:
                stopped_early = True
                break
        rec = save(not stopped_early)
    finally:
        bar.close()
        gen.model.eval()
    return rec
