"""The ``motionstreamer`` generator: streaming text-to-motion, autoregressive over causal latents.

What it is (REFERENCE.md "Generators the paper starts from": MotionStreamer):

* a frozen causal temporal autoencoder (:mod:`._tae`: 223-d SMPL features <-> 16-d
  latents, 4x in time) — a motion of T frames is ``ceil(T / 4)`` latents;
* a causal transformer over the (per-dimension standardised) latents with the MiniLM
  sentence embedding as a prefix token (:mod:`._ar`);
* a small MLP diffusion head with AdaLN that denoises the next latent given the
  transformer output and the timestep. **The head predicts x0** (the clean latent), so
  the DPO error is ``e(x) = ||x0_theta(z_t, t, h) - z||^2`` averaged over the valid
  latents and their 16 channels (REFERENCE "Diffusion-DPO");
* classifier-free guidance (the text is replaced by a learned "no text" token for
  ``text_drop`` = 10% of the training samples; at sampling
  ``x0 = x0_u + guidance_scale * (x0_c - x0_u)``);
* end of motion: a learned stop logit on the transformer output after each latent.
  :meth:`MotionStreamer.sample` ignores it and produces exactly ``condition.n_frames``
  frames (``ceil(n / 4)`` latents decoded, then cropped); :func:`stream` without a length
  stops when the stop probability exceeds ``stop_threshold``;
* Two-Forward training: a first pass without gradients predicts every latent from the
  ground-truth prefix (a short DDIM run of the head), a share of the ground-truth input
  latents is replaced by those predictions, and the loss is taken on a second pass over
  the mixed inputs. Reading of REFERENCE's "a share of the ground-truth latents (decaying
  over training) is replaced": the share of ground truth that the model sees decays over
  training, from 1 to ``1 - two_forward_share`` (linearly over the first 60% of the
  steps), i.e. the replaced share grows from 0 to ``two_forward_share``. SFT during
  DPO (:meth:`MotionStreamer.sft_error`) uses the final share.

Sampling batches all K candidates of all conditions together; the initial noise of
candidate j of condition i comes from ``(seed, i, j)`` alone, and DDIM (eta 0) is
deterministic, so the same seed gives the same motions. Motions start above the origin
facing +X (the TAE works on canonicalised clips; :meth:`denoising_error` canonicalises
the motions it is given the same way).

DPO: :meth:`draw_noise` gives one timestep per sample (B,) and noise (B, L, 16) for the
latent sequences; :meth:`denoising_error` encodes each motion with the frozen TAE, runs
the transformer on the ground-truth prefix (teacher forcing) and returns the head's
error. ``trainable_parameters("head")`` freezes everything but the head (the paper's
setting), so the transformer then runs without building a graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from physmodpo_core import hookimpl

from ._reference import FrozenReference

__all__ = ["MotionStreamerParams", "MotionStreamer", "default_checkpoint", "train_motionstreamer", "stream",
           "PARAM_GROUPS"]

FORMAT = "physmodpo-motionstreamer-1"
PARAM_GROUPS = ("all", "head", "transformer")
DOWN = 4
FPS = 30.0


@dataclass(frozen=True)
class MotionStreamerParams:
    """Params of the ``motionstreamer`` generator.

    The sizes apply only to ``checkpoint: none`` (an untrained model); a checkpoint brings
    its own architecture, TAE and latent statistics.
    """

    checkpoint: str = ""  #: "" = the shipped physmodpo_data/models/motionstreamer.safetensors; "none" = untrained
    tae: str = ""  #: untrained model only: the TAE checkpoint ("" = the shipped tae.safetensors)
    width: int = 192
    layers: int = 4
    heads: int = 4
    ff: int = 384
    dropout: float = 0.1
    head_width: int = 128
    head_blocks: int = 3
    diffusion_steps: int = 1000
    text_drop: float = 0.1  #: training: share of samples whose text is blanked (classifier-free guidance)
    guidance_scale: float = 2.5  #: classifier-free guidance scale (1 = conditional only)
    sample_steps: int = 50  #: DDIM steps (eta 0) per latent in sample() (the loop's candidates)
    stream_steps: int = 25  #: DDIM steps per latent in stream() (real-time use)
    two_forward_share: float = 0.3  #: final share of input latents replaced by first-pass predictions
    two_forward_steps: int = 4  #: DDIM steps of the first pass's predictions
    head_repeats: int = 2  #: pretraining: diffusion draws per latent and step
    max_latents: int = 256  #: longest latent sequence (256 latents = 34 s)
    stop_threshold: float = 0.5  #: stream without a length: stop when P(end) exceeds this
    seed: int = 0  #: initialisation seed of an untrained model

    def __post_init__(self):
        if min(self.width, self.layers, self.heads, self.ff, self.head_width, self.head_blocks) <= 0:
            raise ValueError("model sizes must be positive")
        if self.width % self.heads:
            raise ValueError(f"width ({self.width}) must be a multiple of heads ({self.heads})")
        if self.sample_steps < 1 or self.stream_steps < 1 or self.diffusion_steps < 2 or self.two_forward_steps < 1 or self.head_repeats < 1:
            raise ValueError("sample_steps, two_forward_steps and head_repeats must be >= 1, diffusion_steps >= 2")
        if not (0 <= self.text_drop < 1 and 0 <= self.dropout < 1 and 0 <= self.two_forward_share <= 1
                and 0 < self.stop_threshold < 1):
            raise ValueError("text_drop, dropout, two_forward_share and stop_threshold must be probabilities")
        if self.guidance_scale < 0:
            raise ValueError(f"guidance_scale must be >= 0, got {self.guidance_scale}")
        if self.max_latents < 2:
            raise ValueError(f"max_latents must be >= 2, got {self.max_latents}")


def default_checkpoint() -> Path:
    """The shipped checkpoint, inside the physmodpo_data package."""
    from physmodpo_data import default_path

    return default_path().parent / "models" / "motionstreamer.safetensors"


def _n_latents(n_frames: int) -> int:
    return -(-int(n_frames) // DOWN)


def _frames_at_30(m) -> int:
    return m.n_frames if abs(m.fps - FPS) < 1e-6 else m.resample(FPS).n_frames


class MotionStreamer(FrozenReference):
    """The generator (see the module docstring); implements the Generator protocol."""

    name = "motionstreamer"
    fps = FPS

    def __init__(self, params: MotionStreamerParams | None = None):
        import torch

        from physmodpo_core.skeleton import smpl_skeleton

        from ._ar import Schedule

        self._torch = torch
        self.params = params or MotionStreamerParams()
        self.skeleton = smpl_skeleton()
        self.schedule = Schedule(self.params.diffusion_steps)
        self.training_info: dict = {}
        self.reference_model = None
        self.latent_mean = self.latent_std = None  # torch (16,)
        self._selection = "all"
        self._cache: dict[int, tuple[Any, Any]] = {}
        self.checkpoint_path = ""
        ck = self.params.checkpoint
        if ck.strip().lower() == "none":
            from ._tae import load_tae

            self.tae = load_tae(self.params.tae or None)
            self.model = self._build(self._sizes_from_params(), self.params.seed)
        else:
            self.model = None
            self.load(str(default_checkpoint()) if ck == "" else ck)
        self.model.eval()

    # ------------------------------------------------------------------ construction
    def _sizes_from_params(self) -> dict:
        p = self.params
        return dict(width=p.width, layers=p.layers, heads=p.heads, ff=p.ff, dropout=p.dropout,
                    head_width=p.head_width, head_blocks=p.head_blocks)

    @staticmethod
    def _build(sizes: dict, seed: int = 0):
        import torch

        from physmodpo_core.text import TEXT_DIM

        from ._ar import ARModel

        state = torch.random.get_rng_state()
        torch.manual_seed(int(seed))
        try:
            return ARModel(latent_dim=16, text_dim=TEXT_DIM, **{k: v for k, v in sizes.items()
                                                                 if k not in ("latent_dim", "text_dim")})
        finally:
            torch.random.set_rng_state(state)

    def _ensure_statistics(self, motions=None) -> None:
        """Per-dimension latent mean / std over ``motions`` (default: the train split); fitted once."""
        if self.latent_mean is not None:
            return
        from physmodpo_core.data.dataset import load_default

        from ._tae import canonical_features

        motions = list(motions) if motions is not None else load_default("train")
        z, valid = self.tae.latents_from_features([canonical_features(m) for m in motions])
        flat = z[valid]
        self.latent_mean = flat.mean(0)
        self.latent_std = flat.std(0).clamp_min(1e-3)

    # ------------------------------------------------------------------ inputs
    def _text(self, texts: Sequence[str]):
        from physmodpo_core.text import encode_texts

        return self._torch.from_numpy(encode_texts([str(t) for t in texts]))

    @staticmethod
    def _check_conditions(conditions) -> list:
        from physmodpo_core.types import check_conditions

        return check_conditions(conditions, who="motionstreamer")

    def _latents(self, motions):
        """Standardised latents (B, L, 16) of motions (canonicalised, encoded by the frozen TAE), valid (B, L)."""
        from physmodpo_core.types import Motion

        from ._tae import canonical_features

        torch = self._torch
        self._ensure_statistics()
        rows = []
        for i, m in enumerate(motions):
            if not isinstance(m, Motion):
                raise ValueError(f"motions[{i}] is a {type(m).__name__}, not a Motion")
            hit = self._cache.get(id(m))
            if hit is None or hit[0] is not m:
                z, _ = self.tae.latents_from_features([canonical_features(m)])
                hit = (m, ((z[0] - self.latent_mean) / self.latent_std))
                if len(self._cache) >= 1024:
                    self._cache.pop(next(iter(self._cache)))
                self._cache[id(m)] = hit
            rows.append(hit[1])
        n = max(r.shape[0] for r in rows)
        z = torch.zeros(len(rows), n, 16)
        valid = torch.zeros(len(rows), n, dtype=torch.bool)
        for i, r in enumerate(rows):
            z[i, :r.shape[0]] = r
            valid[i, :r.shape[0]] = True
        return z, valid

    # ------------------------------------------------------------------ core passes
    def _context(self, model, text, keep, z):
        """Transformer outputs h (B, L, W): h[:, i] conditions the prediction of z[:, i]."""
        return model.transformer(text, keep, z[:, :-1])

    def _quick_predict(self, model, h, steps: int, generator=None):
        """A short DDIM run of the head (no guidance) from fresh noise: predicted latents (..., 16)."""
        torch = self._torch
        x = torch.randn(*h.shape[:-1], 16, generator=generator)
        hc = model.head.cond(h)
        ts = self.schedule.ddim_timesteps(steps)
        for i, t in enumerate(ts):
            t_prev = ts[i + 1] if i + 1 < len(ts) else -1
            ab, abp = self.schedule.ab(torch.tensor(t)), self.schedule.ab(torch.tensor(t_prev))
            x0 = model.head(x, torch.full(x.shape[:-1], t, dtype=torch.long), hc=hc).clamp(-8, 8)
            eps = (x - ab.sqrt() * x0) / (1 - ab).sqrt()
            x = abp.sqrt() * x0 + (1 - abp).sqrt() * eps
        return x

    def _two_forward_inputs(self, model, text, keep, z, share: float, generator=None):
        """Inputs of the second pass: z with a ``share`` of its latents replaced by first-pass predictions."""
        torch = self._torch
        if share <= 0:
            return z
        was = model.training
        with torch.no_grad():
            model.eval()
            try:
                pred = self._quick_predict(model, self._context(model, text, keep, z), self.params.two_forward_steps,
                                           generator)
            finally:
                model.train(was)
        swap = torch.rand(z.shape[:2], generator=generator) < share
        return torch.where(swap[..., None], pred, z)

    def _head_error(self, model, h, z, valid, timesteps, noise):
        x_t = self.schedule.q_sample(z, timesteps, noise)
        pred = model.head(x_t, timesteps, h)
        v = valid.float()
        return (((pred - z) ** 2).mean(-1) * v).sum(1) / v.sum(1).clamp_min(1.0)

    def _check_noise(self, timesteps, noise, b: int, n: int):
        torch = self._torch
        timesteps = torch.as_tensor(timesteps, dtype=torch.long)
        noise = torch.as_tensor(noise, dtype=torch.float32)
        if timesteps.dim() == 1 and timesteps.shape[0] == b:
            timesteps = timesteps[:, None].expand(b, n)
        if timesteps.dim() != 2 or timesteps.shape[0] != b or timesteps.shape[1] < n:
            raise ValueError(f"timesteps must have shape ({b},) or ({b}, >= {n}) (per sample or per latent), "
                             f"got {tuple(timesteps.shape)}")
        if noise.shape[:1] != (b,) or noise.dim() != 3 or noise.shape[1] < n or noise.shape[2] != 16:
            raise ValueError(f"noise must have shape ({b}, >= {n}, 16), got {tuple(noise.shape)}")
        if int(timesteps.min()) < 0 or int(timesteps.max()) >= self.schedule.n:
            raise ValueError(f"timesteps must lie in [0, {self.schedule.n})")
        return timesteps[:, :n], noise[:, :n]

    def _error(self, model, motions, conditions, timesteps, noise, share: float = 0.0):
        motions, conditions = list(motions), self._check_conditions(conditions)
        if len(motions) != len(conditions):
            raise ValueError(f"{len(motions)} motions but {len(conditions)} conditions")
        z, valid = self._latents(motions)
        timesteps, noise = self._check_noise(timesteps, noise, z.shape[0], z.shape[1])
        torch = self._torch
        text = self._text([c.text for c in conditions])
        keep = torch.ones(len(conditions))
        z_in = z
        if share > 0:
            gen = torch.Generator().manual_seed(int(timesteps.sum()) * 7919 + int(timesteps[:, 0].sum())
                                                + int(noise[:, 0, 0].mul(1e4).round().abs().sum()))
            z_in = self._two_forward_inputs(model, text, keep, z, share, gen)
        h = self._context(model, text, keep, z_in)
        return self._head_error(model, h, z, valid, timesteps, noise)

    # ------------------------------------------------------------------ sampling
    def _denoise(self, model, h, x, scale: float, steps: int):
        """DDIM (eta 0) of one latent per row: h (B or 2B, W) -> x0 (B, 16) from initial noise x (B, 16)."""
        torch = self._torch
        b = x.shape[0]
        cfg = h.shape[0] == 2 * b
        ts = self.schedule.ddim_timesteps(steps)
        # every AdaLN modulation of every step at once (they depend on t and h only)
        mods = model.head.precompute(model.head.t_embed(torch.tensor(ts)), model.head.cond(h))
        ab_all = self.schedule.ab(torch.tensor(ts + [-1]))
        sa, s1a = ab_all.sqrt().tolist(), (1 - ab_all).sqrt().tolist()
        for i in range(len(ts)):
            xin = torch.cat([x, x]) if cfg else x
            x0 = model.head.fast(xin, i, mods)
            if cfg:
                x0 = x0[b:] + scale * (x0[:b] - x0[b:])
            x0 = x0.clamp(-8, 8)
            eps = (x - sa[i] * x0) / s1a[i]
            x = sa[i + 1] * x0 + s1a[i + 1] * eps
        return x

    def _feed(self, model, z_new, pos: int, cache, cfg: bool):
        """Feed latents z_new (B, 16) at sequence position pos + 1; returns (h (B', W), cache)."""
        torch = self._torch
        emb = model.transformer.embed(z_new[:, None], pos)
        if cfg:
            emb = torch.cat([emb, emb])
        h, cache = model.transformer.step(emb, cache)
        return h[:, -1], cache

    def _prefill(self, model, text, scale: float, z_hist=None):
        """Prefix pass, plus the history ``z_hist`` (B, L, 16) after a text switch: (h of the last
        token (B', W), cache); B' = 2B with guidance."""
        torch = self._torch
        from ._ar import sinusoid

        b = text.shape[0]
        cfg = scale != 1.0
        keep = torch.cat([torch.ones(b), torch.zeros(b)]) if cfg else torch.ones(b)
        txt = torch.cat([text, text]) if cfg else text
        tok = model.transformer.text_token(txt, keep)[:, None] + sinusoid(torch.zeros(1), model.transformer.width)
        x = tok
        if z_hist is not None and z_hist.shape[1]:
            emb = model.transformer.embed(z_hist, 0)
            x = torch.cat([tok, torch.cat([emb, emb]) if cfg else emb], dim=1)
        h, cache = model.transformer.step(x, None)
        return h[:, -1], cache

    def generate_latents(self, texts: Sequence[str], init_noise, n_latents: int, *, guidance_scale: float | None = None,
                         sample_steps: int | None = None):
        """Standardised latents (B, n, 16) for texts, from initial noise (B, >= n, 16)."""
        torch = self._torch
        p = self.params
        scale = p.guidance_scale if guidance_scale is None else float(guidance_scale)
        steps = p.sample_steps if sample_steps is None else int(sample_steps)
        if n_latents > p.max_latents:
            raise ValueError(f"motionstreamer generates at most {p.max_latents} latents "
                             f"({p.max_latents * DOWN} frames); {n_latents} asked")
        model = self.model
        was = model.training
        model.eval()
        out = []
        try:
            with torch.inference_mode():
                text = self._text(texts)
                h, cache = self._prefill(model, text, scale)
                for i in range(n_latents):
                    zi = self._denoise(model, h, init_noise[:, i], scale, steps)
                    out.append(zi)
                    if i + 1 < n_latents:
                        h, cache = self._feed(model, zi, i, cache, scale != 1.0)
        finally:
            model.train(was)
        return torch.stack(out, dim=1)

    def _to_tae(self, z):
        return z * self.latent_std + self.latent_mean

    def sample(self, conditions: Sequence, k: int, seed: int) -> list[list]:
        """``k`` candidates per condition, all in one batch; each exactly ``condition.n_frames`` long."""
        from physmodpo_core.representation import decode

        torch = self._torch
        conditions = self._check_conditions(conditions)
        if isinstance(k, bool) or int(k) != k or int(k) < 1:
            raise ValueError(f"k must be a positive integer, got {k!r}")
        k = int(k)
        self._ensure_statistics()
        lens = [_n_latents(c.n_frames) for c in conditions]
        n = max(lens)
        b = len(conditions) * k
        noise = torch.zeros(b, n, 16)
        for ci, c in enumerate(conditions):
            for j in range(k):
                ss = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, ci, j])
                g = torch.Generator().manual_seed(int(ss.generate_state(1)[0]))
                noise[ci * k + j, :lens[ci]] = torch.randn(lens[ci], 16, generator=g)
        texts = [c.text for c in conditions for _ in range(k)]
        z = self.generate_latents(texts, noise, n)
        feats = self.tae.features_from_latents(self._to_tae(z))
        out = []
        for ci, c in enumerate(conditions):
            row = []
            for j in range(k):
                f = feats[ci * k + j, :c.n_frames]
                row.append(decode(f, FPS, name=f"{c.id or 'cond'}/k{j}",
                                  meta={"condition_id": c.id, "candidate": j, "seed": int(seed),
                                        "generator": self.name, "text": c.text}))
            out.append(row)
        return out

    def stream(self, text: str, seed: int = 0, *, n_frames: int | None = None, max_seconds: float = 20.0,
               new_text: str | None = None, new_text_at: int | None = None, guidance_scale: float | None = None,
               sample_steps: int | None = None, min_seconds: float = 1.0) -> Iterator:
        """Yield the motion as it is generated: one 4-frame :class:`Motion` chunk per latent.

        Each chunk's ``meta`` holds ``start`` (its first frame's index) and ``text``. With
        ``n_frames`` the stream ends after exactly that many frames; without, it ends when the
        learned stop probability exceeds ``stop_threshold`` (not before ``min_seconds`` after the
        start or a text switch) or after ``max_seconds``. DDIM uses ``sample_steps`` steps per latent
        (default: the ``stream_steps`` param). ``new_text`` takes over from frame
        ``new_text_at`` on (rounded up to a latent boundary): the transformer's prefix token
        becomes the new text and the history is kept.
        """
        from physmodpo_core.representation import decode

        torch = self._torch
        p = self.params
        if not isinstance(text, str) or (new_text is not None and not isinstance(new_text, str)):
            raise ValueError("stream: texts must be strings")
        if n_frames is not None and int(n_frames) < 1:
            raise ValueError(f"stream: n_frames must be >= 1, got {n_frames}")
        if (new_text is None) != (new_text_at is None):
            raise ValueError("stream: new_text and new_text_at come together")
        if new_text_at is not None and int(new_text_at) < 0:
            raise ValueError(f"stream: new_text_at must be >= 0, got {new_text_at}")
        limit = _n_latents(n_frames) if n_frames is not None else max(1, int(math.ceil(max_seconds * FPS / DOWN)))
        if limit > p.max_latents:
            raise ValueError(f"stream: at most {p.max_latents * DOWN} frames ({p.max_latents * DOWN / FPS:.0f} s)")
        scale = p.guidance_scale if guidance_scale is None else float(guidance_scale)
        steps = p.stream_steps if sample_steps is None else int(sample_steps)
        if steps < 1:
            raise ValueError(f"stream: sample_steps must be >= 1, got {steps}")
        cfg = scale != 1.0
        switch_lat = None if new_text_at is None else _n_latents(int(new_text_at))
        self._ensure_statistics()
        model = self.model
        gen = torch.Generator().manual_seed(int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x57]).generate_state(1)[0]))
        min_lat = int(math.ceil(min_seconds * FPS / DOWN))
        was = model.training
        model.eval()
        try:
            current = text
            with torch.inference_mode():
                h, cache = self._prefill(model, self._text([current]), scale)
                z_hist = torch.zeros(1, 0, 16)
                prev_xy = np.zeros((1, 2), np.float32)
                since = 0
                for i in range(limit):
                    if switch_lat is not None and i == switch_lat and new_text != current:
                        current = new_text
                        h, cache = self._prefill(model, self._text([current]), scale, z_hist)
                        since = 0
                    x = torch.randn(1, 16, generator=gen)
                    zi = self._denoise(model, h, x, scale, steps)
                    z_hist = torch.cat([z_hist, zi[:, None]], dim=1)
                    f = self.tae.decode_last(self._to_tae(z_hist), prev_xy)[0]
                    prev_xy = f[-1:, 0:2].copy()
                    start = i * DOWN
                    take = DOWN if n_frames is None else min(DOWN, int(n_frames) - start)
                    yield decode(f[:take], FPS, name=f"stream/{start}", meta={"start": start, "text": current})
                    since += 1
                    if i + 1 >= limit:
                        break
                    h, cache = self._feed(model, zi, i, cache, cfg)
                    if n_frames is None and since >= min_lat:
                        p_end = float(torch.sigmoid(model.transformer.stop(h[:1]))[0, 0])
                        if p_end > p.stop_threshold:
                            break
        finally:
            model.train(was)

    # ------------------------------------------------------------------ DPO support
    def draw_noise(self, motions: Sequence, conditions: Sequence, seed: int):
        """``(timesteps (B,) long, noise (B, L, 16))``, L the latents of the longest motion; deterministic.

        One diffusion timestep per sample (all its latents are noised to the same level, as
        the generator contract asks); :meth:`denoising_error` also accepts per-latent
        timesteps (B, L).
        """
        torch = self._torch
        motions = list(motions)
        if not motions or len(motions) != len(list(conditions)):
            raise ValueError(f"draw_noise needs as many motions as conditions (got {len(motions)} and "
                             f"{len(list(conditions))})")
        n = max(_n_latents(_frames_at_30(m)) for m in motions)
        gen = torch.Generator().manual_seed(int(seed) & 0x7FFFFFFFFFFFFFFF)
        t = torch.randint(0, self.schedule.n, (len(motions),), generator=gen)
        return t, torch.randn(len(motions), n, 16, generator=gen)

    def sft_error(self, motions, conditions, timesteps, noise):
        """The Two-Forward loss (B,) on ``motions``: second-pass head error with ``two_forward_share`` of
        the input latents replaced by first-pass predictions (drawn from a seed derived from ``timesteps``)."""
        return self._error(self.model, motions, conditions, timesteps, noise, share=self.params.two_forward_share)

    def trainable_parameters(self, selection: str = "all") -> list:
        """``"head"`` (the diffusion head: the paper's setting), ``"transformer"`` or ``"all"``.

        The selected parameters get ``requires_grad=True``, all others ``False``.
        """
        m = self.model
        if selection == "all":
            chosen = list(m.parameters())
        elif selection == "head":
            chosen = list(m.head.parameters())
        elif selection == "transformer":
            chosen = list(m.transformer.parameters())
        else:
            raise ValueError(f"unknown parameter group {selection!r} for motionstreamer; "
                             f"choose one of {', '.join(PARAM_GROUPS)}")
        ids = {id(q) for q in chosen}
        for q in m.parameters():
            q.requires_grad_(id(q) in ids)
        self._selection = selection
        return chosen

    def set_training(self, mode: bool) -> None:
        """Training mode for the head; the transformer (dropout) only when it is being trained."""
        mode = bool(mode)
        self.model.head.train(mode)
        self.model.transformer.train(mode and self._selection in ("all", "transformer"))

    # ------------------------------------------------------------------ persistence
    def config(self) -> dict:
        return {"format": FORMAT, "model": dict(self.model.config), "diffusion_steps": self.schedule.n,
                "tae": {k: v for k, v in self.tae.config.items() if k != "history_tail"},
                "training": self.training_info}

    def save(self, path: str) -> None:
        """Transformer, head, TAE and latent statistics to ``path`` (.safetensors) and the config (.json), atomically."""
        torch = self._torch
        from ._tae import save_checkpoint

        self._ensure_statistics()
        tensors = {f"model.{k}": v for k, v in self.model.state_dict().items()}
        tensors.update({f"tae.net.{k}": v for k, v in self.tae.net.state_dict().items()})
        tensors["tae.normalizer.mean"] = torch.from_numpy(np.asarray(self.tae.norm.mean, np.float32).copy())
        tensors["tae.normalizer.std"] = torch.from_numpy(np.asarray(self.tae.norm.std, np.float32).copy())
        tensors["latent.mean"] = self.latent_mean
        tensors["latent.std"] = self.latent_std
        p = Path(path)
        if p.suffix != ".safetensors":
            p = p.with_name(p.name + ".safetensors")
        save_checkpoint(p, tensors, self.config())

    def load(self, path: str) -> None:
        """Load a checkpoint written by :meth:`save` (its architecture and TAE replace the current ones)."""
        from physmodpo_core.representation import Normalizer

        from ._ar import Schedule
        from ._tae import TAE, CausalTAE, read_checkpoint

        p = Path(path)
        if p.suffix not in (".safetensors", ".json"):
            p = p.with_name(p.name + ".safetensors")
        hint = ("train one with `physmodpo train generator configs/train-motionstreamer.yaml`"
                if p.with_suffix(".safetensors") == default_checkpoint() else "a checkpoint written by save()")
        tensors, cfg = read_checkpoint(p, FORMAT, "motionstreamer", hint)
        try:
            model = self._build(cfg["model"])
            model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")}, strict=True)
            tcfg = cfg["tae"]
            net = CausalTAE(**tcfg["net"])
            net.load_state_dict({k[8:]: v for k, v in tensors.items() if k.startswith("tae.net.")}, strict=True)
            tae = TAE(net, Normalizer(tensors["tae.normalizer.mean"].numpy(), tensors["tae.normalizer.std"].numpy()),
                      tcfg)
            lm, ls = tensors["latent.mean"].float(), tensors["latent.std"].float()
            if lm.shape != (16,) or ls.shape != (16,):
                raise ValueError(f"latent statistics have shape {tuple(lm.shape)}")
            if int(cfg["diffusion_steps"]) != self.schedule.n:
                self.schedule = Schedule(int(cfg["diffusion_steps"]))
        except (KeyError, RuntimeError, TypeError, ValueError) as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ValueError(f"{p}: motionstreamer checkpoint does not match its config ({msg})") from None
        was = self.model.training if self.model is not None else False
        self.model = model
        self.model.train(was)
        self.tae = tae
        self.latent_mean, self.latent_std = lm, ls
        self.training_info = dict(cfg.get("training", {}))
        self.reference_model = None
        self._selection = "all"
        self._cache.clear()
        self.checkpoint_path = str(p.with_suffix(".safetensors"))

    # ------------------------------------------------------------------ training from scratch
    def pretrain(self, motions, settings, out: str, *, resume: bool = False, progress: bool = True) -> dict:
        """Two-Forward training on ``motions`` (see :func:`._ms_train.pretrain`); returns the record."""
        from ._ms_train import pretrain

        return pretrain(self, motions, settings, out, resume=resume, progress=progress)


def stream(text: str, seed: int = 0, *, generator: MotionStreamer | None = None, n_frames: int | None = None,
           max_seconds: float = 20.0, new_text: str | None = None, new_text_at: int | None = None,
           guidance_scale: float | None = None, sample_steps: int | None = None) -> Iterator:
    """Stream a motion for ``text`` (see :meth:`MotionStreamer.stream`); builds the shipped model if none given."""
    g = generator or MotionStreamer()
    yield from g.stream(text, seed, n_frames=n_frames, max_seconds=max_seconds, new_text=new_text,
                        new_text_at=new_text_at, guidance_scale=guidance_scale, sample_steps=sample_steps)


def train_motionstreamer(out: str, *, steps: int = 2400, seed: int = 0, batch_size: int = 16, lr: float = 5e-4,
                         warmup_steps: int = 100, max_frames: int = 256, max_minutes: float = 0.0,
                         checkpoint_every: int = 200, resume: bool = False, progress: bool = True,
                         threads: int = 1, tae: str = "", **params) -> dict:
    """Train ``motionstreamer`` from scratch on the embedded train split; write ``out`` (.safetensors + .json).

    ``params`` are :class:`MotionStreamerParams` fields (model sizes...). Returns the training record
    (``steps``, ``planned_steps``, ``seconds``, ``final_loss``, ``history``).
    """
    import torch

    from physmodpo_core.data.dataset import load_default

    from ._ms_train import MSTrainSettings

    if threads > 0:
        torch.set_num_threads(int(threads))
    gen = MotionStreamer(MotionStreamerParams(checkpoint="none", tae=tae, seed=seed, **params))
    settings = MSTrainSettings(steps=steps, batch_size=batch_size, lr=lr, warmup_steps=warmup_steps,
                               max_frames=max_frames, checkpoint_every=checkpoint_every,
                               max_seconds=max_minutes * 60.0, seed=seed)
    return gen.pretrain(load_default("train"), settings, out, resume=resume, progress=progress)


@hookimpl
def physmodpo_register_generators(register):
    register("motionstreamer", factory=MotionStreamer, params=MotionStreamerParams,
             summary="streaming autoregressive text-to-motion: causal TAE latents, causal transformer, "
                     "MLP diffusion head (x0, AdaLN), Two-Forward training")
