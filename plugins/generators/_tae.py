"""Causal temporal autoencoder (TAE): 223-d SMPL features <-> 16-d continuous latents, 4x in time.

Input: features of :func:`physmodpo_core.representation.encode` (30 fps), canonicalised
(:func:`physmodpo_core.evaluator.canonicalize`: frame 0's pelvis above the origin,
facing +X) and normalised by a :class:`~physmodpo_core.representation.Normalizer`
fitted on the train split and stored in the checkpoint. One change inside the TAE
(:func:`to_internal`): the root's x, y channels are replaced by per-frame steps, and the
decoder's steps are summed back (:func:`from_internal`). The representation stores the
root position absolutely, which a local convolution can only copy through a 16-d latent
with errors of tens of centimetres once a clip has walked a few metres; steps are small,
bounded and the same wherever the body is. The running sum is causal, so streaming
decoding carries the last root position forward.

Architecture (all convolutions are causal: left padding only, so nothing looks ahead):

* encoder: conv k3 -> residual block -> [strided conv k4/s2 -> residual block] x 2
  -> conv k3 to 16 channels. Latent ``j`` depends on frames ``<= 4j + 3`` only.
* decoder: conv k3 -> residual block -> [repeat x2 -> conv k3 -> residual block] x 2
  -> conv k3 to 223 channels. Frames ``4j .. 4j+3`` depend on latents ``<= j`` only,
  which is what lets the generator decode while it streams (:meth:`CausalTAE.decode`
  over a sliding window of :attr:`TAE.decode_context` latents is exact).

A clip of T frames gives ``ceil(T / 4)`` latents: the clip is padded at the end by
repeating its last frame to a multiple of 4 (padding at the end never changes the
earlier latents), and decoding crops back to T frames.

Training (:func:`train_tae`): random windows of train clips (each turned as the clip was
turned by then: canonicalised on a random earlier frame, then moved to the origin), a smooth-L1 loss on
normalised features plus an FK term (metres, :func:`~physmodpo_core.representation.positions_t`
of the decoded rotations against the true joint positions), a small latent L2 penalty
and Gaussian noise on the latents during training (so the decoder tolerates the small
errors of a generator that predicts latents). Then :func:`finetune_decoder` trains the
decoder alone (encoder and latents unchanged) with joint velocity and acceleration terms:
a reconstruction loss alone leaves frame-to-frame jitter (the shipped TAE's reconstructions
had 2.5x the jerk of the real clips before it, 0.9x after). :func:`evaluate_tae` reports the
mean per-joint position error (metres) on whole clips of a split, globally and root-relative.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from physmodpo_core.checkpoint import read_checkpoint, save_checkpoint  # noqa: F401 (re-exported)
from physmodpo_core.representation import FEATURE_DIM, Normalizer, decode, encode, positions_t
from physmodpo_core.types import CANONICAL_FPS, Motion

__all__ = ["CausalTAE", "TAE", "DOWN", "LATENT_DIM", "FORMAT", "default_tae_path", "load_tae", "train_tae",
           "evaluate_tae", "canonical_features", "save_checkpoint", "read_checkpoint"]

DOWN = 4
LATENT_DIM = 16
FORMAT = "physmodpo-tae-1"


def canonical_features(motion: Motion) -> np.ndarray:
    """Raw (un-normalised) canonicalised features (T, 223) of an SMPL motion."""
    from physmodpo_core.evaluator import canonicalize

    return canonicalize(encode(motion)).astype(np.float32)


# ---------------------------------------------------------------------------------------------- layers
class CausalConv(nn.Module):
    def __init__(self, c_in: int, c_out: int, k: int, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.pad = (k - 1) * dilation + 1 - stride
        self.conv = nn.Conv1d(c_in, c_out, k, stride=stride, dilation=dilation)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, C, T)
        return self.conv(F.pad(x, (self.pad, 0)))


class ResBlock(nn.Module):
    def __init__(self, c: int, dilation: int = 1):
        super().__init__()
        self.c1 = CausalConv(c, c, 3, dilation=dilation)
        self.c2 = CausalConv(c, c, 1)

    def forward(self, x):
        return x + self.c2(F.silu(self.c1(F.silu(x))))


class Up(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.conv = CausalConv(c, c, 3)

    def forward(self, x):
        return self.conv(torch.repeat_interleave(x, 2, dim=-1))


class CausalTAE(nn.Module):
    """The network; see the module docstring. Works on normalised features (B, T, 223), T % 4 == 0."""

    def __init__(self, feature_dim: int = FEATURE_DIM, latent_dim: int = LATENT_DIM, width: int = 160):
        super().__init__()
        self.config = dict(feature_dim=feature_dim, latent_dim=latent_dim, width=width)
        w = width
        self.enc = nn.Sequential(
            CausalConv(feature_dim, w, 3), ResBlock(w, 1),
            CausalConv(w, w, 4, stride=2), ResBlock(w, 1),
            CausalConv(w, w, 4, stride=2), ResBlock(w, 1), ResBlock(w, 2),
            nn.SiLU(), CausalConv(w, latent_dim, 3))
        self.dec = nn.Sequential(
            CausalConv(latent_dim, w, 3), ResBlock(w, 1), ResBlock(w, 2),
            Up(w), ResBlock(w, 1),
            Up(w), ResBlock(w, 1),
            nn.SiLU(), CausalConv(w, feature_dim, 3))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[1] % DOWN:
            raise ValueError(f"TAE input length must be a multiple of {DOWN}, got {x.shape[1]}")
        return self.enc(x.transpose(1, 2)).transpose(1, 2)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.dec(z.transpose(1, 2)).transpose(1, 2)


def to_internal(f):
    """Raw features (..., T, 223) -> the TAE's input: root x, y replaced by per-frame steps.

    Step 0 is the position itself (its step from the origin), so :func:`from_internal`
    recovers the positions exactly by a running sum. Works on numpy arrays and tensors.
    """
    if isinstance(f, torch.Tensor):
        out = f.clone()
        out[..., 1:, 0:2] = f[..., 1:, 0:2] - f[..., :-1, 0:2]
        return out
    out = np.array(f, dtype=np.float32, copy=True)
    out[..., 1:, 0:2] = f[..., 1:, 0:2] - f[..., :-1, 0:2]
    return out


def from_internal(g, offset=None):
    """Inverse of :func:`to_internal`; ``offset`` (..., 2) is added to every root x, y (stream decoding)."""
    if isinstance(g, torch.Tensor):
        xy = torch.cumsum(g[..., 0:2], dim=-2)
        if offset is not None:
            xy = xy + torch.as_tensor(offset, dtype=g.dtype)[..., None, :]
        return torch.cat([xy, g[..., 2:]], dim=-1)
    out = np.array(g, dtype=np.float32, copy=True)
    out[..., 0:2] = np.cumsum(out[..., 0:2], axis=-2)
    if offset is not None:
        out[..., 0:2] += np.asarray(offset, np.float32)[..., None, :]
    return out


def _pad_to_multiple(f: np.ndarray) -> np.ndarray:
    t = f.shape[0]
    n = -(-t // DOWN) * DOWN
    if n == t:
        return f
    return np.concatenate([f, np.repeat(f[-1:], n - t, axis=0)], axis=0)


class TAE:
    """A trained TAE with its normaliser: motions <-> latents (frozen; used by the generator).

    Attributes:
        net: the :class:`CausalTAE`.
        norm: the feature :class:`Normalizer`.
        config: the checkpoint's JSON config.
        decode_context: latents of history that make a sliding-window decode exact.
    """

    def __init__(self, net: CausalTAE, norm: Normalizer, config: dict | None = None):
        self.net = net.eval()
        for p in self.net.parameters():
            p.requires_grad_(False)
        self.norm = norm
        self.config = dict(config or {})
        self._mean = torch.from_numpy(np.asarray(norm.mean, np.float32))
        self._std = torch.from_numpy(np.asarray(norm.std, np.float32))
        self.decode_context = 12  # the decoder's receptive field is ~11 latents (tests check exactness)

    # features ---------------------------------------------------------------------------------
    def latents_from_features(self, feats: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, L, 16) latents and (B, L) validity for raw feature arrays of any lengths."""
        if not feats:
            raise ValueError("TAE: no motions to encode")
        lens = [-(-f.shape[0] // DOWN) for f in feats]
        lmax = max(lens)
        x = np.zeros((len(feats), lmax * DOWN, FEATURE_DIM), np.float32)
        for i, f in enumerate(feats):
            p = _pad_to_multiple(np.asarray(f, np.float32))
            x[i, :p.shape[0]] = p
            x[i, p.shape[0]:] = p[-1]
        xn = (to_internal(torch.from_numpy(x)) - self._mean) / self._std
        with torch.no_grad():
            z = self.net.encode(xn)
        valid = torch.arange(lmax)[None] < torch.tensor(lens)[:, None]
        return z, valid

    def encode_motions(self, motions: Sequence[Motion]) -> tuple[torch.Tensor, torch.Tensor]:
        """Latents of motions (canonicalised first): (B, L, 16), validity (B, L)."""
        return self.latents_from_features([canonical_features(m) for m in motions])

    def features_from_latents(self, z: torch.Tensor) -> np.ndarray:
        """Raw features (B, 4L, 223) from latents (B, L, 16) that start a motion."""
        with torch.no_grad():
            xn = self.net.decode(z)
        return from_internal(xn * self._std + self._mean).numpy()

    def decode_motions(self, z: torch.Tensor, n_frames: Sequence[int], names: Sequence[str] | None = None,
                       metas: Sequence[dict] | None = None) -> list[Motion]:
        f = self.features_from_latents(z)
        out = []
        for i, n in enumerate(n_frames):
            out.append(decode(f[i, :n], CANONICAL_FPS, name=names[i] if names else "",
                              meta=metas[i] if metas else None))
        return out

    def decode_last(self, z_hist: torch.Tensor, prev_xy) -> np.ndarray:
        """Raw features (B, 4, 223) of the frames of the newest latent in ``z_hist`` (B, L, 16).

        ``prev_xy`` (B, 2) is the root x, y of the frame before them (zeros at the start of a
        motion). Decodes only the last :attr:`decode_context` latents (exact: the decoder is
        causal and its receptive field is shorter than the window).
        """
        win = z_hist[:, -self.decode_context:]
        with torch.no_grad():
            g = self.net.decode(win)[:, -DOWN:] * self._std + self._mean
        return from_internal(g, torch.as_tensor(np.asarray(prev_xy, np.float32))).numpy()


# ---------------------------------------------------------------------------------------------- checkpoints
def default_tae_path() -> Path:
    from physmodpo_data import default_path

    return default_path().parent / "models" / "tae.safetensors"


_CACHE: dict[tuple, TAE] = {}


def load_tae(path: str | os.PathLike | None = None) -> TAE:
    """The TAE at ``path`` (default: the shipped ``physmodpo_data/models/tae.safetensors``), cached."""
    p = Path(path) if path is not None else default_tae_path()
    p = p.with_suffix(".safetensors")
    key = (str(p.resolve()), p.stat().st_mtime_ns if p.exists() else 0)
    if key in _CACHE:
        return _CACHE[key]
    tensors, config = read_checkpoint(p, FORMAT, "TAE", "train one with `physmodpo train tae`")
    try:
        net = CausalTAE(**config["net"])
        norm = Normalizer(tensors.pop("normalizer.mean").numpy(), tensors.pop("normalizer.std").numpy())
        net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net.")})
    except (KeyError, RuntimeError, TypeError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{p}: TAE checkpoint does not match its config ({msg})") from None
    tae = TAE(net, norm, config)
    _CACHE[key] = tae
    return tae


# ---------------------------------------------------------------------------------------------- training
def _mpjpe_batch(pred_n: torch.Tensor, true_pos: torch.Tensor, mean, std) -> torch.Tensor:
    pos = positions_t(from_internal(pred_n * std + mean))
    return (pos - true_pos).norm(dim=-1).mean()


def evaluate_tae(tae: TAE, motions: Sequence[Motion]) -> dict[str, float]:
    """Reconstruction error of whole clips: mean per-joint global position error (m), its 95th
    percentile, the root-relative error (m; without the drift of the summed root steps) and the
    feature RMSE (normalised units)."""
    errs, rel, fe = [], [], []
    for m in motions:
        f = canonical_features(m)
        z, _ = tae.latents_from_features([f])
        rec = tae.features_from_latents(z)[0, :f.shape[0]]
        p_true = decode(f).positions
        p_rec = decode(rec).positions
        errs.append(np.linalg.norm(p_true - p_rec, axis=-1).reshape(-1))
        rel.append(np.linalg.norm((p_true - p_true[:, :1]) - (p_rec - p_rec[:, :1]), axis=-1).reshape(-1))
        fe.append(((tae.norm.normalize(to_internal(rec)) - tae.norm.normalize(to_internal(f))) ** 2).mean())
    e = np.concatenate(errs)
    return {"mpjpe_m": float(e.mean()), "p95_m": float(np.percentile(e, 95)),
            "root_relative_mpjpe_m": float(np.concatenate(rel).mean()),
            "feature_rmse": float(np.sqrt(np.mean(fe))), "clips": len(motions)}


def _window(rng: np.random.Generator, f: np.ndarray, window: int, travel: int) -> np.ndarray:
    """A canonicalised window of ``window`` frames (frames repeated at the end of short clips)."""
    from physmodpo_core.evaluator import canonicalize

    t = f.shape[0]
    start = int(rng.integers(0, max(1, t - window + 1)))
    anchor = int(rng.integers(max(0, start - travel), start + 1))
    seg = canonicalize(f[anchor:start + window])[start - anchor:]
    seg[:, 0:2] -= seg[0, 0:2]  # the window starts above the origin (its heading stays varied)
    if seg.shape[0] < window:
        seg = np.concatenate([seg, np.repeat(seg[-1:], window - seg.shape[0], 0)], 0)
    return seg.astype(np.float32)


def train_tae(out: str | os.PathLike, *, steps: int = 1400, seed: int = 0, batch_size: int = 24, window: int = 64,
              lr: float = 1e-3, width: int = 128, fk_weight: float = 1.0, latent_noise: float = 0.05,
              latent_l2: float = 1e-3, root_weight: float = 10.0, max_minutes: float | None = None, threads: int = 1,
              progress: bool = True, test_clips: int = 0) -> dict:
    """Train a TAE on the train split, write it to ``out`` and return figures (test-split MPJPE...).

    ``test_clips`` > 0 evaluates only that many test clips (smoke runs).
    """
    from tqdm.auto import tqdm

    from physmodpo_core.data.dataset import load_default

    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if window < DOWN or window % DOWN:
        raise ValueError(f"window must be a positive multiple of {DOWN}, got {window}")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    torch.set_num_threads(max(1, int(threads)))
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    train = load_default("train")
    feats = [canonical_features(m) for m in train]
    norm = Normalizer.fit([to_internal(f) for f in feats])
    mean, std = torch.from_numpy(norm.mean), torch.from_numpy(norm.std)
    net = CausalTAE(width=width)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / 100) * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, s / steps)))))
    # the root steps are 2 of 223 channels but their errors add up along a clip: weigh them up
    chan_w = torch.ones(FEATURE_DIM)
    chan_w[0:2] = root_weight
    chan_w = chan_w / chan_w.mean()
    weights = np.array([f.shape[0] for f in feats], np.float64)
    weights /= weights.sum()
    history = []
    bar = tqdm(range(steps), desc="train tae", disable=not progress)
    done = 0
    for step in bar:
        idx = rng.choice(len(feats), size=batch_size, p=weights)
        x = torch.from_numpy(np.stack([_window(rng, feats[i], window, 4 * window) for i in idx]))
        xn = (to_internal(x) - mean) / std
        z = net.encode(xn)
        zin = z + latent_noise * torch.randn_like(z) if latent_noise > 0 else z
        rec = net.decode(zin)
        l_feat = (F.smooth_l1_loss(rec, xn, beta=0.1, reduction="none") * chan_w).mean()
        with torch.no_grad():
            true_pos = positions_t(x)
        l_fk = _mpjpe_batch(rec, true_pos, mean, std)
        ramp = min(1.0, step / max(1.0, 0.3 * steps))  # the FK term joins gradually (it slows early learning)
        loss = l_feat + ramp * fk_weight * l_fk + latent_l2 * (z ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        sched.step()
        done = step + 1
        if step % 20 == 0:
            history.append({"step": step, "loss": float(loss.detach()), "feat": float(l_feat.detach()),
                            "fk_m": float(l_fk.detach())})
            bar.set_postfix(feat=f"{history[-1]['feat']:.4f}", fk=f"{history[-1]['fk_m'] * 100:.1f}cm")
        if max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes:
            break
    bar.close()
    train_seconds = time.perf_counter() - t0
    net.eval()
    tae = TAE(net, norm)
    test_set = load_default("test")
    test = evaluate_tae(tae, test_set[:test_clips] if test_clips > 0 else test_set)
    config = {"format": FORMAT, "net": net.config, "down": DOWN, "fps": CANONICAL_FPS,
              "train": {"steps": done, "seed": seed, "batch_size": batch_size, "window": window, "lr": lr,
                        "fk_weight": fk_weight, "root_weight": root_weight, "latent_noise": latent_noise, "latent_l2": latent_l2,
                        "seconds": round(train_seconds, 1), "threads": threads},
              "test": test, "parameters": sum(p.numel() for p in net.parameters()),
              "history_tail": history[-5:]}
    tensors = {f"net.{k}": v for k, v in net.state_dict().items()}
    tensors["normalizer.mean"] = mean
    tensors["normalizer.std"] = std
    path = save_checkpoint(out, tensors, config)
    return {"path": str(path), "steps": done, "seconds": round(train_seconds, 1), "test": test,
            "parameters": config["parameters"], "history": history}


def _motion_terms(feat_raw: torch.Tensor, true_pos: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Velocity (m/s) and acceleration (m/s^2) errors of FK joint positions against the truth."""
    pos = positions_t(feat_raw)
    dv = torch.diff(pos, dim=-3) - torch.diff(true_pos, dim=-3)
    da = torch.diff(pos, n=2, dim=-3) - torch.diff(true_pos, n=2, dim=-3)
    return dv.norm(dim=-1).mean() * CANONICAL_FPS, da.norm(dim=-1).mean() * CANONICAL_FPS ** 2


def finetune_decoder(src: str | os.PathLike, out: str | os.PathLike, *, steps: int = 600, seed: int = 1,
                     batch_size: int = 24, window: int = 64, lr: float = 3e-4, vel_weight: float = 0.5,
                     acc_weight: float = 0.02, fk_weight: float = 1.0, latent_noise: float = 0.05,
                     max_minutes: float | None = None, progress: bool = True, test_clips: int = 0) -> dict:
    """Fine-tune only the decoder of the TAE at ``src`` for smooth output; write ``out``.

    The encoder (hence every latent, and any generator trained on them) is unchanged. The
    loss adds to the reconstruction terms the errors of joint velocities and accelerations
    (FK positions), which removes the frame-to-frame jitter a pure reconstruction loss
    leaves (it shows as jerk and foot skating).
    """
    from tqdm.auto import tqdm

    from physmodpo_core.data.dataset import load_default

    base = load_tae(src)
    net = CausalTAE(**base.net.config)
    net.load_state_dict(base.net.state_dict())
    for q in net.enc.parameters():
        q.requires_grad_(False)
    norm = base.norm
    mean, std = torch.from_numpy(norm.mean), torch.from_numpy(norm.std)
    chan_w = torch.ones(FEATURE_DIM)
    chan_w[0:2] = float(base.config.get("train", {}).get("root_weight", 10.0))
    chan_w = chan_w / chan_w.mean()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    feats = [canonical_features(m) for m in load_default("train")]
    weights = np.array([f.shape[0] for f in feats], np.float64)
    weights /= weights.sum()
    params = list(net.dec.parameters())
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=1e-4)
    t0 = time.perf_counter()
    history, done = [], 0
    bar = tqdm(range(steps), desc="tae decoder", disable=not progress)
    for step in bar:
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / steps))
        idx = rng.choice(len(feats), size=batch_size, p=weights)
        x = torch.from_numpy(np.stack([_window(rng, feats[i], window, 4 * window) for i in idx]))
        xn = (to_internal(x) - mean) / std
        with torch.no_grad():
            z = net.encode(xn)
            true_pos = positions_t(x)
        rec = net.decode(z + latent_noise * torch.randn_like(z))
        raw = from_internal(rec * std + mean)
        l_feat = (F.smooth_l1_loss(rec, xn, beta=0.1, reduction="none") * chan_w).mean()
        l_fk = (positions_t(raw) - true_pos).norm(dim=-1).mean()
        l_v, l_a = _motion_terms(raw, true_pos)
        loss = l_feat + fk_weight * l_fk + vel_weight * l_v + acc_weight * l_a
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        done = step + 1
        if step % 20 == 0:
            history.append({"step": step, "feat": float(l_feat.detach()), "fk_m": float(l_fk.detach()),
                            "vel_ms": float(l_v.detach()), "acc_ms2": float(l_a.detach())})
            bar.set_postfix(fk=f"{history[-1]['fk_m'] * 100:.1f}cm", acc=f"{history[-1]['acc_ms2']:.2f}")
        if max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes:
            break
    bar.close()
    seconds = time.perf_counter() - t0
    net.eval()
    tae = TAE(net, norm)
    test_set = load_default("test")
    test = evaluate_tae(tae, test_set[:test_clips] if test_clips > 0 else test_set)
    config = dict(base.config)
    config.pop("sha256", None)
    config["decoder_finetune"] = {"steps": done, "seed": seed, "lr": lr, "vel_weight": vel_weight,
                                  "acc_weight": acc_weight, "fk_weight": fk_weight, "seconds": round(seconds, 1),
                                  "before": base.config.get("test"), "history_tail": history[-3:]}
    config["test"] = test
    tensors = {f"net.{k}": v for k, v in net.state_dict().items()}
    tensors["normalizer.mean"] = mean
    tensors["normalizer.std"] = std
    path = save_checkpoint(out, tensors, config)
    return {"path": str(path), "steps": done, "seconds": round(seconds, 1), "test": test, "history": history}
