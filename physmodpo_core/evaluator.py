"""Text-motion evaluators (TMR-style): a reward model and an independent judge.

Two contrastive motion/text encoders map motions and captions into a shared,
L2-normalised latent space:

* ``role="reward"`` feeds the ``m2t`` reward (``R_M2T = cos(TMR_text(c), TMR_mot(x'))``);
* ``role="judge"`` is used ONLY for the reported metrics (R-precision, MM-Dist,
  FID, diversity, reported M2T). It has a different motion architecture, a
  different seed and is trained separately on the same train split, so that the
  model that is optimised against is never the one that grades (REFERENCE
  "Text-motion evaluator": never use the same model for both). Each checkpoint's
  config records its role; :func:`load_evaluator` refuses a checkpoint whose role
  differs from the one asked for, and :attr:`Evaluator.model_id` (a hash of the
  weights) lets callers check that two evaluators are different models.

Text side (both roles): frozen all-MiniLM-L6-v2 sentence embeddings
(:func:`physmodpo_core.text.encode_texts`, 384-d) -> a small trainable MLP.

Motion side: the 223-d SMPL features of :func:`physmodpo_core.representation.encode`
at 30 fps, then

1. *canonicalised*: translated so that frame 0's pelvis stands above the origin
   and rotated about the vertical so that frame 0 faces +X (heading from the
   hip and shoulder across-vectors, so it does not depend on the root joint's
   local axis convention). The encoding is therefore invariant to where on the
   floor the motion starts and which way it initially faces;
2. down-sampled by 2 in time (15 fps tokens: halves the cost; text semantics
   live well below 7 Hz);
3. extended by 75 velocity channels (pelvis velocity and pelvis-relative joint
   velocities, canonical frame, m/s) -> :data:`FEATURE_IN` = 298 channels;
4. normalised with a :class:`~physmodpo_core.representation.Normalizer` fitted
   on training crops and stored in the checkpoint.

Any length >= 1 frame is accepted. Training uses random crops of 40..196 frames;
a motion longer than ``window`` (196 frames, 6.5 s) is split into the fewest
equal windows no longer than that, each window is canonicalised on its own
first frame and encoded, and the window embeddings are averaged and
re-normalised. Batches are padded with key-padding masks.

Training: symmetric InfoNCE, temperature 0.1 (REFERENCE), a random caption per
clip per step from ``motion.meta["captions"]``; captions whose MiniLM cosine
exceeds ``negative_threshold`` are masked out as negatives. REFERENCE gives 0.6;
we use **0.8** (the value of the TMR paper): the captions here are generated
from content + style labels and are very alike, so 0.6 would drop 11 % of all
pairs of *different* content ("walks to the left" vs "walks forward") from the
negatives and 74 % of same-content pairs, taking away most of the signal that
separates the content classes; at 0.8 only 1 % of different-content pairs are
masked while near-paraphrases of the same content and style (median cosine
0.82) are (measured on the 1152 captions of the embedded data set).

Metrics (REFERENCE "Metrics"): :func:`retrieval_metrics` gives R@1/2/3 in
batches of 32 (text, motion) pairs with distinct captions, Euclidean distance
in the latent (unit vectors, so MM-Dist lies in [0, 2]), and MM-Dist;
:func:`m2t_score` is the mean of ``(cos + 1) / 2``.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .checkpoint import read_checkpoint, save_checkpoint, sha256_file
from .evaluation import m2t_score  # noqa: F401 (part of this module's API too)
from .representation import FEATURE_DIM, LAYOUT, Normalizer, encode
from .text import TEXT_DIM, encode_texts
from .types import CANONICAL_FPS, Motion, MotionError

__all__ = ["ROLES", "FORMAT", "FEATURE_IN", "DEFAULTS", "Evaluator", "load_evaluator", "default_checkpoint",
           "train_evaluator", "canonicalize", "motion_tokens", "retrieval_metrics", "m2t_score",
           "evaluate_split", "clear_cache"]

ROLES = ("reward", "judge")
FORMAT = "physmodpo-evaluator-v1"
#: frame stride of the tokens (30 fps -> 15 fps).
STRIDE = 2
#: input channels per token: 223 features + 3 pelvis velocity + 72 joint velocities.
FEATURE_IN = FEATURE_DIM + 3 + 72
_HIPS = (1, 2)        # left_hip, right_hip
_SHOULDERS = (16, 17)  # left_shoulder, right_shoulder

#: per-role defaults: architecture, latent size, training seed, hyper-parameters.
DEFAULTS: dict[str, dict[str, Any]] = {
    "reward": {"arch": "transformer", "dim": 256, "seed": 0, "steps": 400, "lr": 5e-4,
               "motion": {"d_model": 128, "layers": 3, "heads": 4, "ff": 256, "dropout": 0.1},
               "text": {"hidden": 256, "dropout": 0.1}},
    "judge": {"arch": "convgru", "dim": 128, "seed": 1, "steps": 1500, "lr": 1e-3,
              "motion": {"hidden": 128, "conv": 128, "dropout": 0.1},
              "text": {"hidden": 192, "dropout": 0.1}},
}
#: the same in a very small size (tests, smoke runs).
TINY: dict[str, dict[str, Any]] = {
    "reward": {"dim": 32, "motion": {"d_model": 32, "layers": 1, "heads": 2, "ff": 64, "dropout": 0.0},
               "text": {"hidden": 32, "dropout": 0.0}},
    "judge": {"dim": 32, "motion": {"hidden": 32, "conv": 32, "dropout": 0.0},
              "text": {"hidden": 32, "dropout": 0.0}},
}


# ---------------------------------------------------------------------------------------------- features
def _check_role(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"unknown evaluator role {role!r} (known: {', '.join(ROLES)})")
    return role


def canonicalize(features: np.ndarray) -> np.ndarray:
    """Features (T, 223) moved so frame 0's pelvis is above the origin, facing +X.

    Translation and a rotation about the vertical act on the pelvis position,
    the pelvis orientation (both 6D columns) and the pelvis-relative joint
    positions; local rotations and contacts are unchanged by them.
    """
    f = np.array(features, dtype=np.float64)
    t = f.shape[0]
    rel = f[:, LAYOUT["positions"]].reshape(t, 24, 3)
    across = (rel[0, _HIPS[0]] - rel[0, _HIPS[1]]) + (rel[0, _SHOULDERS[0]] - rel[0, _SHOULDERS[1]])
    fx, fy = across[1], -across[0]  # forward = across x up
    theta = math.atan2(fy, fx) if (fx * fx + fy * fy) > 1e-12 else 0.0
    c, s = math.cos(-theta), math.sin(-theta)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    root = f[:, LAYOUT["root_pos"]].copy()
    root[:, :2] -= root[0, :2]
    f[:, LAYOUT["root_pos"]] = root @ rz.T
    r6 = f[:, LAYOUT["root_rot"]].reshape(t, 2, 3)
    f[:, LAYOUT["root_rot"]] = (r6 @ rz.T).reshape(t, 6)
    f[:, LAYOUT["positions"]] = (rel @ rz.T).reshape(t, 72)
    return f


def motion_tokens(features: np.ndarray) -> np.ndarray:
    """Un-normalised model input (ceil(T/2), 298) float32 from raw features (T, 223) of one window."""
    f = canonicalize(features)[::STRIDE]
    dt = STRIDE / CANONICAL_FPS
    kin = np.concatenate([f[:, LAYOUT["root_pos"]], f[:, LAYOUT["positions"]]], axis=1)
    vel = np.zeros_like(kin)
    if len(f) > 1:
        vel[1:] = np.diff(kin, axis=0) / dt
        vel[0] = vel[1]
    return np.concatenate([f, vel], axis=1).astype(np.float32)


def _windows(n: int, window: int) -> list[tuple[int, int]]:
    k = max(1, math.ceil(n / window))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def _pad(seqs: Sequence[np.ndarray]):
    import torch

    t = max(len(s) for s in seqs)
    x = np.zeros((len(seqs), t, seqs[0].shape[1]), np.float32)
    valid = np.zeros((len(seqs), t), bool)
    for i, s in enumerate(seqs):
        x[i, :len(s)] = s
        valid[i, :len(s)] = True
    return torch.from_numpy(x), torch.from_numpy(valid)


# ---------------------------------------------------------------------------------------------- model
def _build(config: dict):
    from .evaluator_models import TextHead, build_motion_encoder

    motion = build_motion_encoder(config["arch"], int(config["in_dim"]), int(config["dim"]), dict(config["motion"]))
    text = TextHead(int(config["text_in_dim"]), int(config["dim"]), **dict(config["text"]))
    return motion, text


class Evaluator:
    """A trained text-motion evaluator (inference only).

    Attributes:
        role: ``"reward"`` or ``"judge"``.
        dim: latent size.
        model_id: first 16 hex digits of the weights' SHA-256 (distinct models differ).
        config: the checkpoint's JSON config (architecture, training cost, test metrics).
    """

    def __init__(self, role: str, config: dict, motion_net, text_net, normalizer: Normalizer,
                 model_id: str = "", path: str | None = None) -> None:
        self.role = _check_role(role)
        self.config = config
        self.dim = int(config["dim"])
        self.window = int(config.get("window", 196))
        self.model_id = model_id
        self.path = path
        self.normalizer = normalizer
        self._motion = motion_net.eval()
        self._text = text_net.eval()

    def __repr__(self) -> str:
        return f"Evaluator(role={self.role!r}, arch={self.config.get('arch')!r}, dim={self.dim}, id={self.model_id})"

    # -------------------------------------------------------------- motions
    def _tokens(self, motion: Motion) -> list[np.ndarray]:
        if not isinstance(motion, Motion):
            raise MotionError(f"evaluator: expected a Motion, got {type(motion).__name__}")
        feats = encode(motion)
        return [self.normalizer.normalize(motion_tokens(feats[a:b])).astype(np.float32)
                for a, b in _windows(len(feats), self.window)]

    def encode_tokens(self, seqs: Sequence[np.ndarray], batch_size: int = 64) -> np.ndarray:
        """Unit embeddings (N, dim) of normalised token sequences (each (T_i, 298))."""
        import torch

        out = np.zeros((len(seqs), self.dim), np.float32)
        order = sorted(range(len(seqs)), key=lambda i: len(seqs[i]))
        with torch.inference_mode():
            for s in range(0, len(order), batch_size):
                idx = order[s:s + batch_size]
                x, valid = _pad([seqs[i] for i in idx])
                out[idx] = self._motion(x, valid).numpy()
        return out

    def encode_motions(self, motions: Sequence[Motion]) -> np.ndarray:
        """(N, dim) float32 unit vectors; motions longer than ``window`` frames average their windows."""
        owner, seqs = [], []
        for i, m in enumerate(motions):
            for tok in self._tokens(m):
                owner.append(i)
                seqs.append(tok)
        out = np.zeros((len(motions), self.dim), np.float32)
        if not seqs:
            return out
        emb = self.encode_tokens(seqs)
        np.add.at(out, np.asarray(owner), emb)
        return (out / np.linalg.norm(out, axis=1, keepdims=True).clip(1e-12)).astype(np.float32)

    # -------------------------------------------------------------- texts
    def encode_text_embeddings(self, emb: np.ndarray) -> np.ndarray:
        """(N, dim) unit vectors from precomputed (N, 384) MiniLM embeddings."""
        import torch

        emb = np.asarray(emb, np.float32)
        if emb.ndim != 2 or emb.shape[1] != TEXT_DIM:
            raise ValueError(f"evaluator: text embeddings must have shape (N, {TEXT_DIM}), got {emb.shape}")
        if len(emb) == 0:
            return np.zeros((0, self.dim), np.float32)
        with torch.inference_mode():
            return self._text(torch.from_numpy(emb)).numpy().astype(np.float32)

    def encode_texts(self, texts: Sequence[str]) -> np.ndarray:
        """(N, dim) float32 unit vectors of captions."""
        if isinstance(texts, str):
            raise ValueError("evaluator: encode_texts takes a list of strings, not one string")
        for t in texts:
            if not isinstance(t, str):
                raise ValueError(f"evaluator: captions must be strings, got {type(t).__name__}")
        return self.encode_text_embeddings(encode_texts(list(texts)))

    # -------------------------------------------------------------- scores
    def cosine(self, motions: Sequence[Motion], texts: Sequence[str]) -> np.ndarray:
        """(N,) cosine between each motion and its own text (the paper's R_M2T)."""
        if len(motions) != len(texts):
            raise ValueError(f"evaluator: {len(motions)} motions but {len(texts)} texts")
        return np.sum(self.encode_motions(motions) * self.encode_texts(texts), axis=1)


# ---------------------------------------------------------------------------------------------- checkpoints
def default_checkpoint(role: str) -> Path:
    """``physmodpo_data/models/evaluator-<role>.safetensors``."""
    from physmodpo_data import default_path

    return default_path().parent / "models" / f"evaluator-{_check_role(role)}.safetensors"


_CACHE: dict[tuple, Evaluator] = {}


def clear_cache() -> None:
    """Forget the evaluators :func:`load_evaluator` has loaded in this process."""
    _CACHE.clear()


def load_evaluator(role: str = "reward", path: str | os.PathLike | None = None) -> Evaluator:
    """The evaluator of ``role`` from ``path`` (default: the shipped checkpoint), cached per process.

    ``path`` is the ``.safetensors`` file; its config is the ``.json`` beside it. Every
    problem (unknown role, missing or corrupt files, a checkpoint of the other role)
    is a one-line :class:`ValueError`.
    """
    _check_role(role)
    p = Path(path) if path is not None else default_checkpoint(role)
    if p.suffix == ".json":
        p = p.with_suffix(".safetensors")
    cfg_path = p.with_suffix(".json")
    hint = f"train one with `physmodpo train evaluator --role {role}`"
    if not p.is_file():
        raise ValueError(f"{p}: no evaluator checkpoint ({hint})")
    if not cfg_path.is_file():
        raise ValueError(f"{cfg_path}: evaluator config missing beside the checkpoint ({hint})")
    st = p.stat()
    key = (role, str(p.resolve()), st.st_mtime_ns, st.st_size, cfg_path.stat().st_mtime_ns)
    if key in _CACHE:
        return _CACHE[key]
    tensors, config = read_checkpoint(p, FORMAT, "evaluator", hint)
    if config.get("role") != role:
        raise ValueError(f"{p}: this checkpoint is the {config.get('role')!r} evaluator, not {role!r} "
                         "(the reward and the judge must stay different models)")
    sha = config.get("sha256") or sha256_file(p)  # read_checkpoint has checked a recorded one against the file
    try:
        motion_net, text_net = _build(config)
        norm = Normalizer(tensors.pop("normalizer.mean").numpy(), tensors.pop("normalizer.std").numpy())
        motion_net.load_state_dict({k[len("motion."):]: v for k, v in tensors.items() if k.startswith("motion.")})
        text_net.load_state_dict({k[len("text."):]: v for k, v in tensors.items() if k.startswith("text.")})
        if norm.mean.shape != (int(config["in_dim"]),):
            raise ValueError(f"normalizer has shape {norm.mean.shape}")
    except (KeyError, ValueError, RuntimeError, TypeError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"{p}: checkpoint does not match its config ({msg})") from None
    ev = Evaluator(role, config, motion_net, text_net, norm, model_id=sha[:16], path=str(p))
    _CACHE[key] = ev
    return ev


def _save_checkpoint(out_dir: Path, role: str, motion_net, text_net, norm: Normalizer, config: dict) -> Path:
    """Write ``evaluator-<role>.safetensors`` and ``.json`` atomically (temp files, then rename)."""
    import torch
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"evaluator-{role}.safetensors"
    tensors = {f"motion.{k}": v.detach().contiguous().clone() for k, v in motion_net.state_dict().items()}
    tensors.update({f"text.{k}": v.detach().contiguous().clone() for k, v in text_net.state_dict().items()})
    tensors["normalizer.mean"] = torch.from_numpy(np.asarray(norm.mean, np.float32).copy())
    tensors["normalizer.std"] = torch.from_numpy(np.asarray(norm.std, np.float32).copy())
    return save_checkpoint(target, tensors, config, metadata={"format": FORMAT, "role": role})


# ---------------------------------------------------------------------------------------------- metrics
def _distinct_batches(captions: Sequence[str], batch_size: int, rng: np.random.Generator) -> list[list[int]]:
    """Random batches of ``batch_size`` indices whose captions are pairwise distinct (full batches only).

    With fewer distinct captions than ``batch_size``, one batch of all distinct captions.
    """
    perm = rng.permutation(len(captions))
    n_distinct = len(set(captions))
    size = min(batch_size, n_distinct)
    open_batches: list[tuple[list[int], set]] = []
    full: list[list[int]] = []
    for i in perm:
        c = captions[i]
        for b, seen in open_batches:
            if c not in seen:
                b.append(int(i))
                seen.add(c)
                break
        else:
            open_batches.append(([int(i)], {c}))
        for k, (b, seen) in enumerate(open_batches):
            if len(b) == size:
                full.append(b)
                open_batches.pop(k)
                break
    return full


def retrieval_metrics(motion_emb: np.ndarray, text_emb: np.ndarray, captions: Sequence[str],
                      batch_size: int = 32, rounds: int = 20, seed: int = 0) -> dict[str, float]:
    """R-precision and MM-Dist in batches of ``batch_size`` pairs with distinct captions.

    For each text the batch's motions are ranked by Euclidean distance; ``R@k`` is the
    share of texts whose own motion is in the top k (text-to-motion, as in the T2M
    evaluation code). ``m2t_R@k`` is the other direction (each motion ranks the texts;
    REFERENCE's wording). MM-Dist is the mean distance between each motion and its own
    text. Results are averaged over ``rounds`` random batchings (``seed``). Ties count
    against the pair.
    """
    m = np.asarray(motion_emb, np.float64)
    t = np.asarray(text_emb, np.float64)
    if m.shape != t.shape or m.ndim != 2:
        raise ValueError(f"retrieval: motion embeddings {m.shape} and text embeddings {t.shape} must match")
    if len(captions) != len(m):
        raise ValueError(f"retrieval: {len(captions)} captions for {len(m)} pairs")
    if len(m) < 2:
        raise ValueError("retrieval: needs at least 2 pairs")
    rng = np.random.default_rng(seed)
    hits_t2m = np.zeros(3)
    hits_m2t = np.zeros(3)
    n = 0
    mm = []
    n_batches = 0
    size = 0
    for _ in range(rounds):
        for b in _distinct_batches(list(captions), batch_size, rng):
            d = np.linalg.norm(t[b][:, None] - m[b][None], axis=-1)  # rows: texts, cols: motions
            own = np.diag(d)
            rank_t2m = (d <= own[:, None]).sum(1) - 1  # motions at least as close as the own one
            rank_m2t = (d <= own[None, :]).sum(0) - 1
            for k in range(3):
                hits_t2m[k] += np.sum(rank_t2m <= k)
                hits_m2t[k] += np.sum(rank_m2t <= k)
            n += len(b)
            mm.append(own)
            n_batches += 1
            size = len(b)
    out = {f"R@{k + 1}": float(hits_t2m[k] / n) for k in range(3)}
    out.update({f"m2t_R@{k + 1}": float(hits_m2t[k] / n) for k in range(3)})
    out["mm_dist"] = float(np.concatenate(mm).mean())
    out["batch_size"] = size
    out["batches"] = n_batches
    return out


def _derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    while True:
        p = rng.permutation(n)
        if n < 2 or not np.any(p == np.arange(n)):
            return p


def evaluate_split(ev: Evaluator, motions: Sequence[Motion], seed: int = 0, rounds: int = 20) -> dict[str, float]:
    """Retrieval, MM-Dist and M2T (own vs shuffled captions) of real clips with their first caption."""
    caps = [str(m.meta["captions"][0]) for m in motions]
    me = ev.encode_motions(motions)
    te = ev.encode_texts(caps)
    out = retrieval_metrics(me, te, caps, rounds=rounds, seed=seed)
    rng = np.random.default_rng(seed)
    out["m2t_own"] = m2t_score(me, te)
    out["m2t_shuffled"] = float(np.mean([m2t_score(me, te[_derangement(len(caps), rng)]) for _ in range(10)]))
    return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in out.items()}


# ---------------------------------------------------------------------------------------------- training
class _Clips:
    """Training clips: raw features, captions (indices into one embedding table)."""

    def __init__(self, motions: Sequence[Motion], caption_index: dict[str, int]) -> None:
        self.feats = [encode(m) for m in motions]
        self.caps = [[caption_index[str(c)] for c in m.meta["captions"]] for m in motions]
        self.names = [m.name for m in motions]

    def crop(self, i: int, rng: np.random.Generator, lo: int, hi: int) -> np.ndarray:
        f = self.feats[i]
        n = len(f)
        length = min(n, int(rng.integers(lo, hi + 1)))
        start = int(rng.integers(0, n - length + 1))
        return f[start:start + length]


def _captions_of(motions: Sequence[Motion], split: str) -> None:
    for m in motions:
        caps = m.meta.get("captions")
        if not caps or not all(isinstance(c, str) for c in caps):
            raise ValueError(f"{split} clip {m.name!r} has no captions in motion.meta['captions']")


def train_evaluator(role: str, out_dir: str | os.PathLike | None, *, steps: int | None = None,
                    seed: int | None = None, batch_size: int = 64, lr: float | None = None, weight_decay: float = 0.01,
                    temperature: float = 0.1, negative_threshold: float = 0.8, crop: tuple[int, int] = (40, 196),
                    window: int = 196, eval_every: int = 250, tiny: bool = False, max_clips: int | None = None,
                    progress: bool = True, threads: int | None = None) -> dict[str, Any]:
    """Train the ``role`` evaluator on the embedded train split; write it to ``out_dir``.

    Args:
        role: ``"reward"`` (transformer) or ``"judge"`` (conv + bidirectional GRU).
        out_dir: folder for ``evaluator-<role>.safetensors`` / ``.json`` (``None``: do not save).
        steps: optimiser steps (AdamW, 5 % linear warm-up then cosine decay, grad-norm clip 1);
            default :data:`DEFAULTS` (reward 400, judge 1500: about 5-6 min each on one shared core).
        seed: training seed (default: 0 for the reward, 1 for the judge).
        lr: peak learning rate (default: reward 5e-4, judge 1e-3).
        batch_size: clips per step (sampled without replacement; one random crop and caption each).
        temperature, negative_threshold: InfoNCE temperature; MiniLM caption cosine above
            which two batch entries are not used as each other's negatives.
        crop: (min, max) crop length in 30 fps frames.
        window: longest span encoded at once at inference.
        eval_every: validation every so many steps; the best validation state (mean of
            text-to-motion R@1..3 over the validation split) is kept.
        tiny: a very small model (tests, smoke runs).
        max_clips: use only the first so many train clips (tests).
        threads: torch intra-op threads (default: leave torch's setting).

    Returns:
        A dict: role, steps, seconds (wall) and cpu_seconds (this process's CPU time:
        the cost without the other jobs on a shared machine), losses (first / last 10 % means), best step,
        ``val`` and ``test`` figures (see :func:`evaluate_split`), and ``path``.
    """
    import torch
    from tqdm.auto import tqdm

    from .data.dataset import load_default
    from .evaluator_models import info_nce

    _check_role(role)
    defaults = DEFAULTS[role]
    steps = int(defaults["steps"] if steps is None else steps)
    lr = float(defaults["lr"] if lr is None else lr)
    if int(steps) < 1:
        raise ValueError(f"train_evaluator: steps must be >= 1, got {steps}")
    if not (1 <= crop[0] <= crop[1]):
        raise ValueError(f"train_evaluator: bad crop range {crop}")
    if batch_size < 2:
        raise ValueError("train_evaluator: batch_size must be >= 2 (contrastive loss)")
    if not temperature > 0:
        raise ValueError("train_evaluator: temperature must be positive")
    if threads:
        torch.set_num_threads(int(threads))
    seed = int(defaults["seed"] if seed is None else seed)
    size = dict(defaults, **TINY[role]) if tiny else dict(defaults)
    t0, c0 = time.time(), time.process_time()
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)

    train = load_default("train")
    if max_clips:
        train = train[:int(max_clips)]
    val, test = load_default("val"), load_default("test")
    for name, ms in (("train", train), ("val", val), ("test", test)):
        _captions_of(ms, name)
    all_caps = sorted({str(c) for m in train for c in m.meta["captions"]})
    cap_index = {c: i for i, c in enumerate(all_caps)}
    cap_emb = encode_texts(all_caps)
    cap_sim = cap_emb @ cap_emb.T
    clips = _Clips(train, cap_index)
    lo, hi = int(crop[0]), int(crop[1])

    # normaliser: 4 random crops per clip (crops are what the model sees)
    nrng = np.random.default_rng(seed + 1000)
    norm = Normalizer.fit([motion_tokens(clips.crop(i, nrng, lo, hi)) for i in range(len(train)) for _ in range(4)])

    config: dict[str, Any] = {
        "format": FORMAT, "role": role, "arch": size["arch"], "dim": int(size["dim"]), "in_dim": FEATURE_IN,
        "text_in_dim": TEXT_DIM, "motion": size["motion"], "text": size["text"], "window": int(window),
        "stride": STRIDE, "fps": CANONICAL_FPS, "text_encoder": "all-MiniLM-L6-v2 (frozen)",
        "canonical": "frame 0 pelvis at the floor origin, facing +X",
    }
    motion_net, text_net = _build(config)
    params = list(motion_net.parameters()) + list(text_net.parameters())
    opt = torch.optim.AdamW(params, lr=lr, weight_decay=weight_decay)
    warm = max(1, int(0.05 * steps))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / warm) * 0.5 * (1 + math.cos(math.pi * min(1.0, s / max(1, steps)))))
    emb_t = torch.from_numpy(cap_emb)

    def make_eval() -> Evaluator:
        return Evaluator(role, config, motion_net, text_net, norm)

    def val_score() -> float:
        r = evaluate_split(make_eval(), val, seed=seed, rounds=5)
        motion_net.train()
        text_net.train()
        return (r["R@1"] + r["R@2"] + r["R@3"]) / 3.0

    losses: list[float] = []
    best = (-1.0, 0, None)
    bs = min(batch_size, len(train))
    motion_net.train()
    text_net.train()
    bar = tqdm(range(steps), desc=f"evaluator {role}", disable=not progress, dynamic_ncols=True, leave=False)
    for step in bar:
        idx = rng.choice(len(train), size=bs, replace=False)
        toks = [norm.normalize(motion_tokens(clips.crop(int(i), rng, lo, hi))).astype(np.float32) for i in idx]
        ci = np.array([clips.caps[int(i)][int(rng.integers(len(clips.caps[int(i)])))] for i in idx])
        x, valid = _pad(toks)
        neg = torch.from_numpy((cap_sim[ci][:, ci] > negative_threshold) & ~np.eye(bs, dtype=bool))
        loss = info_nce(motion_net(x, valid), text_net(emb_t[ci]), neg, temperature)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
        losses.append(float(loss.item()))
        if step % 10 == 0:
            bar.set_postfix(loss=f"{np.mean(losses[-50:]):.3f}")
        if (step + 1) % eval_every == 0 or step + 1 == steps:
            score = val_score()
            if score > best[0]:
                state = ({k: v.detach().clone() for k, v in motion_net.state_dict().items()},
                         {k: v.detach().clone() for k, v in text_net.state_dict().items()})
                best = (score, step + 1, state)
    bar.close()
    motion_net.load_state_dict(best[2][0])
    text_net.load_state_dict(best[2][1])
    motion_net.eval()
    text_net.eval()
    seconds, cpu_seconds = time.time() - t0, time.process_time() - c0
    ev = make_eval()
    k = max(1, len(losses) // 10)
    result: dict[str, Any] = {
        "role": role, "seed": seed, "steps": int(steps), "seconds": round(seconds, 1),
        "cpu_seconds": round(cpu_seconds, 1), "batch_size": bs,
        "lr": lr, "temperature": temperature, "negative_threshold": negative_threshold, "crop": [lo, hi],
        "train_clips": len(train), "best_step": best[1], "best_val_mean_R": round(best[0], 4),
        "loss_first": round(float(np.mean(losses[:k])), 4), "loss_last": round(float(np.mean(losses[-k:])), 4),
        "threads": torch.get_num_threads(),
        "val": evaluate_split(ev, val, seed=seed),
        "test": evaluate_split(ev, test, seed=seed),
    }
    config["train"] = {k_: v for k_, v in result.items() if k_ not in ("val", "test")}
    config["metrics"] = {"val": result["val"], "test": result["test"]}
    if out_dir is not None:
        path = _save_checkpoint(Path(out_dir), role, motion_net, text_net, norm, config)
        result["path"] = str(path)
        clear_cache()
    else:
        result["path"] = None
    return result
