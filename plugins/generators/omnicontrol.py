"""The ``omnicontrol`` generator: text + sparse spatial control, MDM-style diffusion (x0 prediction).

What it is (REFERENCE.md, "Generators the paper starts from": OmniControl):

* a transformer denoiser over Normalizer-normalised 223-d SMPL features
  (:mod:`physmodpo_core.representation`; Normalizer fitted on the train split and stored in
  the checkpoint) whose output is an x0 estimate (with a skip connection, see
  :mod:`._mdm`), conditioned on a MiniLM sentence embedding
  (:func:`physmodpo_core.text.encode_texts`) and the timestep, with classifier-free
  guidance (text dropped for ``text_drop`` of the training samples);
* a ControlNet-like control branch over the hint (normalised global target positions of
  the controlled joints, plus the mask) joining every denoiser layer through
  zero-initialised projections (:mod:`._mdm`);
* spatial guidance at sampling: ``loss = sum ||(FK(x) - hint) * mask|| / n_controlled``
  on differentiable FK positions of the predicted clean motion, and
  ``x <- x - control_scale * sigma_t^2 * grad`` repeated ``guidance_iters`` times per
  DDIM step (``guidance_iters_final`` in the last ``guidance_final_steps`` steps);
* "cross" training (:func:`physmodpo_core.control.sample_training_mask`): a random set of
  controlled joints and a random density per sample, no control at all for
  ``p_no_control`` of them;
* DDIM sampling (eta 0) of K candidates for a batch of conditions in one batch.

Differences from the public OmniControl, on purpose:

* The guidance acts on the model's x0 prediction (then the DDIM step carries it to
  x_{t-1}) rather than on the DDPM posterior mean, because DDIM with eta 0 has no
  posterior variance; sigma_t^2 is the noise variance ``1 - alpha_bar_t`` of the step.
* The public schedule (10 iterations per step, 500 in the last 10 steps) costs minutes
  per batch on a CPU core; the counts are params with CPU-sane defaults, and
  ``guidance_min_var`` floors sigma_t^2 so that the few final iterations still act.
* Windows are translated so that their first pelvis position is above the origin (the
  clips start there), so targets from real clips started at frame 0 are in range.
* The root rule: see :func:`OmniControl._guide`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from physmodpo_core import hookimpl
from physmodpo_core.npzio import atomic_write

from ._reference import FrozenReference

__all__ = ["OmniControlParams", "OmniControl", "default_checkpoint"]

FORMAT = "physmodpo-omnicontrol"
PARAM_GROUPS = ("all", "control", "denoiser")


@dataclass(frozen=True)
class OmniControlParams:
    """Params of the ``omnicontrol`` generator.

    The model sizes and ``x0_smooth`` apply only to ``checkpoint: none`` (an untrained
    model); a checkpoint brings its own architecture.
    """

    checkpoint: str = ""  #: "" = the shipped physmodpo_data/models/omnicontrol.safetensors; "none" = untrained
    width: int = 192
    layers: int = 4
    heads: int = 4
    ff: int = 384
    control_width: int = 64
    control_ff: int = 128
    patch: int = 2  #: consecutive frames per transformer token
    dropout: float = 0.0  #: (dropout costs a third of a CPU training step; the model is far from overfitting)
    diffusion_steps: int = 1000
    text_drop: float = 0.1  #: training: share of samples whose text is dropped (classifier-free guidance)
    p_no_control: float = 0.25  #: training: share of samples with no spatial control
    w_fk: float = 0.0  #: training: weight of the FK joint-position loss (MDM's geometric losses; m^2)
    w_vel: float = 0.0  #: training: weight of the FK joint-velocity loss ((m/s)^2)
    w_foot: float = 0.0  #: training: weight of the foot-contact loss (speed of feet the data has planted, (m/s)^2)
    guidance_scale: float = 2.5  #: classifier-free guidance scale (1 = conditional model only)
    sample_steps: int = 50  #: DDIM steps (eta 0)
    control_scale: float = 1.0  #: spatial guidance scale (0 = off); metres per iteration at sigma_t^2 = 1
    guidance_iters: int = 1  #: spatial-guidance iterations per DDIM step
    guidance_iters_final: int = 10  #: ... in the last guidance_final_steps steps
    guidance_final_steps: int = 5
    guidance_smooth: float = 5.0  #: Gaussian spread (frames) of the guidance gradient over time (0 = none)
    x0_smooth: float = 1.25  #: temporal Gaussian (frames) on the x0 estimate, part of the model (0 = off; checkpoint none only)
    guidance_min_var: float = 0.1  #: floor of sigma_t^2 in the guidance step (keeps the last steps effective)
    seed: int = 0  #: initialisation seed of an untrained model

    def __post_init__(self):
        if min(self.width, self.layers, self.heads, self.ff, self.control_width, self.control_ff, self.patch) <= 0:
            raise ValueError("model sizes must be positive")
        if self.width % self.heads or self.control_width % self.heads:
            raise ValueError("width and control_width must be multiples of heads")
        if self.sample_steps <= 0 or self.diffusion_steps <= 1:
            raise ValueError("sample_steps must be positive and diffusion_steps > 1")
        if self.guidance_iters < 0 or self.guidance_iters_final < 0 or self.guidance_final_steps < 0:
            raise ValueError("guidance iteration counts must be >= 0")
        if min(self.control_scale, self.guidance_scale, self.guidance_smooth, self.guidance_min_var,
               self.x0_smooth) < 0:
            raise ValueError("control_scale, guidance_scale, guidance_smooth, guidance_min_var and x0_smooth must be >= 0")
        if min(self.w_fk, self.w_vel, self.w_foot) < 0:
            raise ValueError("w_fk, w_vel and w_foot must be >= 0")
        if not (0 <= self.text_drop < 1 and 0 <= self.p_no_control <= 1 and 0 <= self.dropout < 1):
            raise ValueError("text_drop, p_no_control and dropout must be probabilities")


def default_checkpoint() -> Path:
    """The shipped checkpoint, inside the physmodpo_data package."""
    from physmodpo_data import default_path

    return default_path().parent / "models" / "omnicontrol.safetensors"


def _weights_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    return p if p.suffix == ".safetensors" else p.with_name(p.name + ".safetensors")


class OmniControl(FrozenReference):
    """The generator (see the module docstring); implements the Generator protocol."""

    name = "omnicontrol"
    fps = 30.0

    def __init__(self, params: OmniControlParams | None = None):
        import torch

        from physmodpo_core.skeleton import smpl_skeleton

        from ._mdm import Schedule

        self.params = params or OmniControlParams()
        self.skeleton = smpl_skeleton()
        self.schedule = Schedule(self.params.diffusion_steps)
        self.training_info: dict = {}
        self.reference_model = None
        self.normalizer = None  # physmodpo_core.representation.Normalizer
        self.hint_mean = self.hint_std = None  # (24, 3) float32
        self.x0_smooth = float(self.params.x0_smooth)  # a checkpoint brings its own
        ck = self.params.checkpoint
        if ck.strip().lower() == "none":
            self.model = self._build(self._sizes_from_params(), seed=self.params.seed)
        else:
            self.model = None
            self.load(str(default_checkpoint()) if ck == "" else ck)
        self.model.eval()
        self._torch = torch

    # ------------------------------------------------------------------ construction
    def _sizes_from_params(self) -> dict:
        p = self.params
        return dict(width=p.width, layers=p.layers, heads=p.heads, ff=p.ff, control_width=p.control_width,
                    control_heads=p.heads, control_ff=p.control_ff, dropout=p.dropout, patch=p.patch,
                    diffusion_steps=p.diffusion_steps)

    @staticmethod
    def _build(sizes: dict, seed: int = 0):
        import torch

        from physmodpo_core.representation import FEATURE_DIM
        from physmodpo_core.text import TEXT_DIM

        from ._mdm import ControlDenoiser

        state = torch.random.get_rng_state()
        torch.manual_seed(int(seed))
        try:
            return ControlDenoiser(**{"feature_dim": FEATURE_DIM, "text_dim": TEXT_DIM, **sizes})
        finally:
            torch.random.set_rng_state(state)

    def set_statistics(self, normalizer, hint_mean: np.ndarray, hint_std: np.ndarray) -> None:
        """Install the feature normaliser and hint statistics (fitted on the training split)."""
        self.normalizer = normalizer
        self.hint_mean = np.asarray(hint_mean, np.float32).reshape(24, 3)
        self.hint_std = np.asarray(hint_std, np.float32).reshape(24, 3)

    def _ensure_statistics(self) -> None:
        if self.normalizer is None:
            from ._train import fit_statistics, prepare_clips
            from physmodpo_core.data.dataset import load_default

            self.set_statistics(*fit_statistics(prepare_clips(load_default("train"), encode_text=False)))

    # ------------------------------------------------------------------ tensors
    def _stats_t(self):
        t = self._torch
        return (t.from_numpy(self.normalizer.mean), t.from_numpy(self.normalizer.std),
                t.from_numpy(self.hint_mean), t.from_numpy(self.hint_std))

    def _text(self, conditions) -> Any:
        from physmodpo_core.text import encode_texts

        return self._torch.from_numpy(encode_texts([c.text for c in conditions]))

    def _hint(self, conditions, n: int):
        """(B, n, 96) hint, (B,) has-control flags, (B, n, 24, 3) targets, (B, n, 24) mask."""
        torch = self._torch
        b = len(conditions)
        targets = np.zeros((b, n, 24, 3), np.float32)
        mask = np.zeros((b, n, 24), np.float32)
        for i, c in enumerate(conditions):
            if c.has_control:
                if c.targets.shape[1] != 24:
                    raise ValueError(f"condition {c.id!r}: omnicontrol controls the 24 SMPL joints, "
                                     f"got targets for {c.targets.shape[1]}")
                m = min(n, c.n_frames)
                targets[i, :m] = c.targets[:m]
                mask[i, :m] = c.mask[:m]
        targets, mask = torch.from_numpy(targets), torch.from_numpy(mask)
        return self.hint_from(targets, mask), (mask.sum((1, 2)) > 0).float(), targets, mask

    def hint_from(self, targets, mask):
        """The control branch's input from raw targets (B, T, 24, 3) and mask (B, T, 24)."""
        _, _, hm, hs = self._stats_t()
        rel = (targets - hm) / hs * mask[..., None]
        return self._torch.cat([rel, mask[..., None]], dim=-1).flatten(-2)

    def _features(self, motions):
        """Normalised features (B, T, D) padded to the longest motion, and valid (B, T)."""
        from physmodpo_core.representation import encode
        from physmodpo_core.types import Motion

        torch = self._torch
        feats = []
        for i, m in enumerate(motions):
            if not isinstance(m, Motion):
                raise ValueError(f"motions[{i}] is a {type(m).__name__}, not a Motion")
            feats.append(encode(m))
        n = max(f.shape[0] for f in feats)
        x = np.zeros((len(feats), n, feats[0].shape[1]), np.float32)
        valid = np.zeros((len(feats), n), bool)
        for i, f in enumerate(feats):
            x[i, :len(f)] = self.normalizer.normalize(f)
            valid[i, :len(f)] = True
        return torch.from_numpy(x), torch.from_numpy(valid)

    @staticmethod
    def _check_conditions(conditions) -> list:
        from physmodpo_core.types import check_conditions

        return check_conditions(conditions, who="omnicontrol")

    # ------------------------------------------------------------------ sampling
    def denoise(self, model, x_t, t, text, text_keep, valid, hint=None, has_control=None):
        """The x0 estimate: the network's output, low-passed over time (see ``x0_smooth``).

        Every path -- training, sampling, the DPO errors -- goes through here, so the
        smoothing is part of the model. Why: a briefly trained small denoiser makes
        temporally white errors; at 30 fps they turn into jerks of 10^4..10^5 m/s^3
        (real clips: 20..500). A Gaussian of ``x0_smooth`` frames (a normalised convolution
        over the valid frames) passes the motion's own band (response 0.8 at 2 Hz for
        1.25 frames) and removes that jitter.
        """
        x0 = model(x_t, t, text, text_keep, valid, hint, has_control)
        kernel = self._smooth_kernel()
        if kernel is None:
            return x0
        v = valid.to(x0.dtype)
        num = self._conv((x0 * v[..., None]).transpose(1, 2), kernel).transpose(1, 2)
        den = self._conv(v[:, None], kernel)[:, 0].clamp_min(1e-6)[..., None]
        return num / den

    def _smooth_kernel(self):
        s = self.x0_smooth
        if s <= 0:
            return None
        if getattr(self, "_smooth_cache", (None, None))[0] != s:
            r = int(np.ceil(3 * s))
            k = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
            self._smooth_cache = (s, self._torch.tensor(k / k.sum(), dtype=self._torch.float32).view(1, 1, -1))
        return self._smooth_cache[1]

    def predict_x0(self, model, x_t, t, text, valid, hint, has_control, guidance_scale: float):
        """Classifier-free-guided x0 prediction (text dropped in the unconditional half; control kept)."""
        torch = self._torch
        b = x_t.shape[0]
        keep = torch.ones(b)
        if guidance_scale == 1.0:
            return self.denoise(model, x_t, t, text, keep, valid, hint, has_control)
        both = self.denoise(model, torch.cat([x_t, x_t]), torch.cat([t, t]), torch.cat([text, text]),
                     torch.cat([keep, torch.zeros(b)]), torch.cat([valid, valid]),
                     None if hint is None else torch.cat([hint, hint]),
                     None if has_control is None else torch.cat([has_control, has_control]))
        cond, uncond = both[:b], both[b:]
        return uncond + guidance_scale * (cond - uncond)

    def _guide(self, x0, targets, mask, sigma2: float, iters: int):
        """Spatial guidance on the normalised x0 estimate: ``iters`` gradient steps on
        ``loss = sum over controlled (frame, joint) of ||FK(x) - target||``.

        Each step is taken in raw feature units (metres for the root, 6D rotation entries
        for the joints) -- ``x <- x - control_scale * sigma_t^2 * grad_raw`` -- and mapped
        back to normalised units; a step on the normalised features would scale every
        channel by its variance (the pelvis height, std 3 cm, would hardly move while its
        horizontal position, std 1-2 m, would jump). The loss is summed, not averaged:
        with absolute per-frame features each controlled frame is moved by its own
        targets, so more keyframes must not shrink the step of each.

        The root rule. OmniControl's representation is relative: its root channels are
        velocities integrated over time, and it zeroes the gradient of the root's rotation
        velocity so that guidance cannot spin the whole integrated trajectory to reach a
        target. Ours stores the root ABSOLUTELY (position and 6D orientation per frame), so:

        * the root-orientation channels' gradient is zeroed (the same rule: guidance never
          turns the whole body to move a limb; limbs move through their own joints);
        * the root-position gradient is kept (it is the only way a pelvis target can be
          met, and with absolute positions it cannot accumulate into a drift), but it acts
          on single frames only, where a velocity representation spreads it over every
          later frame; so it is spread over neighbouring frames with a Gaussian of
          ``guidance_smooth`` frames (a normalised convolution: a lone keyframe keeps
          its full step, dense keyframes are averaged), which moves the body smoothly
          instead of teleporting it at the keyframes. The joint-rotation gradient is spread
          the same way, for the same reason (a limb bent at a keyframe alone is a jerk).
        """
        torch = self._torch
        from physmodpo_core.representation import LAYOUT, positions_t

        mean, std, _, _ = self._stats_t()
        step = self.params.control_scale * max(sigma2, self.params.guidance_min_var)
        kernel = self._guidance_kernel()
        rr, lr = LAYOUT["root_rot"], LAYOUT["local_rot"]
        keyed = (mask.sum(-1) > 0).float()  # (B, T) frames with any target
        den = None
        if kernel is not None:
            den = self._conv(keyed[:, None], kernel)[:, 0].clamp_min(1.0)[..., None]  # (B, T, 1)
        raw = (x0 * std + mean).detach()
        for _ in range(iters):
            with torch.enable_grad():
                x = raw.clone().requires_grad_(True)
                pos = positions_t(x, self.skeleton)
                d = ((pos - targets) ** 2).sum(-1).add(1e-9).sqrt() * mask
                (grad,) = torch.autograd.grad(d.sum(), x)
            grad[..., rr] = 0.0
            if kernel is not None:
                g = grad[..., :lr.stop]  # root position, (zeroed) root orientation, joint rotations
                grad[..., :lr.stop] = self._conv(g.transpose(1, 2), kernel).transpose(1, 2) / den
            raw = raw - step * grad
        return (raw - mean) / std

    @staticmethod
    def _conv(x, kernel):
        """Same-length 1-D convolution of (B, C, T) along T, channel by channel."""
        import torch.nn.functional as F

        b, c, n = x.shape
        return F.conv1d(x.reshape(b * c, 1, n), kernel, padding=kernel.shape[-1] // 2).reshape(b, c, n)

    def _guidance_kernel(self):
        s = self.params.guidance_smooth
        if s <= 0:
            return None
        r = int(np.ceil(3 * s))
        k = np.exp(-0.5 * (np.arange(-r, r + 1) / s) ** 2)
        return self._torch.tensor(k, dtype=self._torch.float32).view(1, 1, -1)  # peak 1

    def _initial_noise(self, conditions, k: int, seed: int, n: int):
        """(len(conditions) * k, n, D) starting noise; row (condition c, candidate j) is drawn from
        its own generator, seeded by (seed, c.id or its index, j), and is zero past c.n_frames, so a
        candidate does not depend on which other conditions share the batch, or in which order."""
        import zlib

        torch = self._torch
        d = self.normalizer.mean.shape[0]
        x = torch.zeros(len(conditions) * k, n, d)
        for ci, c in enumerate(conditions):
            key = zlib.crc32(c.id.encode()) if c.id else ci
            for j in range(k):
                state = np.random.SeedSequence([seed & 0xFFFFFFFF, key, j, 0 if c.id else 1]).generate_state(2)
                g = torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))
                x[ci * k + j, :c.n_frames] = torch.randn(c.n_frames, d, generator=g)
        return x

    def sample(self, conditions: Sequence, k: int, seed: int) -> list[list]:
        """``k`` candidates per condition, drawn in one batch; the same seed gives the same motions.

        Returns one list per condition of ``k`` motions (30 fps, ``condition.n_frames`` long),
        ``meta`` holding ``condition_id``, ``candidate``, ``seed``, ``generator`` and ``text``.
        """
        from physmodpo_core.representation import decode

        torch = self._torch
        conditions = self._check_conditions(conditions)
        if int(k) < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        k = int(k)
        self._ensure_statistics()
        p = self.params
        n = max(c.n_frames for c in conditions)
        rep = [c for c in conditions for _ in range(k)]
        b = len(rep)
        valid = torch.zeros(b, n, dtype=torch.bool)
        for i, c in enumerate(rep):
            valid[i, :c.n_frames] = True
        text = self._text(conditions).repeat_interleave(k, dim=0)
        hint, has_control, targets, mask = self._hint(rep, n)
        any_control = bool(has_control.any())
        if not any_control:
            hint = has_control = None
        x = self._initial_noise(conditions, k, int(seed), n)
        was_training = self.model.training
        self.model.eval()
        ts = self.schedule.ddim_timesteps(p.sample_steps)
        try:
            with torch.no_grad():
                for i, t in enumerate(ts):
                    t_prev = ts[i + 1] if i + 1 < len(ts) else -1
                    ab, ab_prev = self.schedule.ab(torch.tensor(t)), self.schedule.ab(torch.tensor(t_prev))
                    tt = torch.full((b,), t, dtype=torch.long)
                    x0 = self.predict_x0(self.model, x, tt, text, valid, hint, has_control, p.guidance_scale)
                    eps = (x - ab.sqrt() * x0) / (1 - ab).sqrt()
                    iters = p.guidance_iters_final if i >= len(ts) - p.guidance_final_steps else p.guidance_iters
                    if any_control and p.control_scale > 0 and iters > 0:
                        x0 = self._guide(x0, targets, mask, float(1 - ab), iters)
                    x = ab_prev.sqrt() * x0 + (1 - ab_prev).sqrt() * eps
        finally:
            self.model.train(was_training)
        feats = self.normalizer.denormalize(x.numpy())
        out = []
        for ci, c in enumerate(conditions):
            row = []
            for j in range(k):
                f = feats[ci * k + j, :c.n_frames]
                row.append(decode(f, 30.0, name=f"{c.id or 'cond'}/k{j}",
                                  meta={"condition_id": c.id, "candidate": j, "seed": int(seed),
                                        "generator": self.name, "text": c.text}))
            out.append(row)
        return out

    # ------------------------------------------------------------------ DPO support
    def draw_noise(self, motions: Sequence, conditions: Sequence, seed: int):
        """``(timesteps (B,) long, noise (B, T, D))``, T the longest motion; deterministic per seed."""
        torch = self._torch
        from physmodpo_core.representation import FEATURE_DIM

        motions = list(motions)
        if not motions or len(motions) != len(conditions):
            raise ValueError(f"draw_noise needs as many motions as conditions (got {len(motions)} and "
                             f"{len(conditions)})")
        # frames after encode's resampling to 30 fps (Motion.resample keeps the first frame)
        n = max(m.n_frames if abs(m.fps - 30.0) < 1e-6 else int(np.floor((m.n_frames - 1) / m.fps * 30.0 + 1e-6)) + 1
                for m in motions)
        gen = torch.Generator().manual_seed(int(seed))
        t = torch.randint(0, self.schedule.n, (len(motions),), generator=gen)
        return t, torch.randn(len(motions), n, FEATURE_DIM, generator=gen)

    def _error(self, model, motions, conditions, timesteps, noise):
        torch = self._torch
        motions, conditions = list(motions), self._check_conditions(conditions)
        if len(motions) != len(conditions):
            raise ValueError(f"{len(motions)} motions but {len(conditions)} conditions")
        self._ensure_statistics()
        x0, valid = self._features(motions)
        b, n, d = x0.shape
        timesteps = torch.as_tensor(timesteps, dtype=torch.long)
        noise = torch.as_tensor(noise, dtype=torch.float32)
        if timesteps.shape != (b,):
            raise ValueError(f"timesteps must have shape ({b},), got {tuple(timesteps.shape)}")
        if noise.shape[0] != b or noise.shape[2] != d or noise.shape[1] < n:
            raise ValueError(f"noise must have shape ({b}, >= {n}, {d}), got {tuple(noise.shape)}")
        if timesteps.min() < 0 or timesteps.max() >= self.schedule.n:
            raise ValueError(f"timesteps must lie in [0, {self.schedule.n})")
        noise = noise[:, :n]
        hint, has_control, _, _ = self._hint(conditions, n)
        if not bool(has_control.any()):
            hint = has_control = None
        x_t = self.schedule.q_sample(x0, timesteps, noise)
        pred = self.denoise(model, x_t, timesteps, self._text(conditions), torch.ones(b), valid, hint, has_control)
        v = valid.float()[..., None]
        return ((pred - x0) ** 2 * v).sum((1, 2)) / (v.sum((1, 2)) * d)

    def sft_error(self, motions, conditions, timesteps, noise):
        """The supervised loss of an x0 predictor: its denoising error on the model."""
        return self.denoising_error(motions, conditions, timesteps, noise)

    def trainable_parameters(self, selection: str = "all") -> list:
        """``"all"``, ``"control"`` (the control branch) or ``"denoiser"`` (everything else)."""
        if selection == "all":
            return list(self.model.parameters())
        if selection == "control":
            return self.model.control_parameters()
        if selection == "denoiser":
            return self.model.denoiser_parameters()
        raise ValueError(f"unknown parameter group {selection!r} for omnicontrol; choose one of {', '.join(PARAM_GROUPS)}")

    def set_training(self, mode: bool) -> None:
        self.model.train(bool(mode))

    # ------------------------------------------------------------------ persistence
    def config(self) -> dict:
        return {"format": FORMAT, "version": 1, "model": dict(self.model.config),
                "diffusion_steps": self.schedule.n, "x0_smooth": self.x0_smooth, "feature_dim": int(self.normalizer.mean.shape[0]),
                "training": self.training_info}

    def save(self, path: str) -> None:
        """Weights + statistics to ``path`` (.safetensors) and the config beside it (.json), atomically."""
        from safetensors.torch import save_file

        self._ensure_statistics()
        torch = self._torch
        wpath = _weights_path(path)
        cfg = self.config()
        tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in self.model.state_dict().items()}
        tensors["normalizer.mean"] = torch.from_numpy(self.normalizer.mean.copy())
        tensors["normalizer.std"] = torch.from_numpy(self.normalizer.std.copy())
        tensors["hint.mean"] = torch.from_numpy(self.hint_mean.copy())
        tensors["hint.std"] = torch.from_numpy(self.hint_std.copy())
        text = json.dumps(cfg, indent=2, sort_keys=True)
        atomic_write(wpath, lambda tmp: save_file(tensors, tmp, metadata={"config": json.dumps(cfg)}))
        atomic_write(wpath.with_suffix(".json"), lambda tmp: Path(tmp).write_text(text + "\n"))

    def load(self, path: str) -> None:
        """Load a checkpoint written by :meth:`save` (its architecture replaces the current one)."""
        from safetensors import safe_open

        from physmodpo_core.representation import Normalizer

        wpath = _weights_path(path)
        if not wpath.is_file():
            hint = " (train one with `physmodpo train generator configs/train-omnicontrol.yaml`)" \
                if wpath == default_checkpoint() else ""
            raise ValueError(f"{wpath}: omnicontrol checkpoint not found{hint}")
        try:
            with safe_open(str(wpath), framework="pt") as f:
                meta = f.metadata() or {}
                tensors = {k: f.get_tensor(k) for k in f.keys()}
            cfg = json.loads(meta["config"])
            if cfg.get("format") != FORMAT:
                raise ValueError("wrong format tag")
            model = self._build(cfg["model"])
            state = {k[len("model."):]: v.float() for k, v in tensors.items() if k.startswith("model.")}
            model.load_state_dict(state, strict=True)
            normalizer = Normalizer(tensors["normalizer.mean"].float().numpy(), tensors["normalizer.std"].float().numpy())
            hm, hs = tensors["hint.mean"].float().numpy(), tensors["hint.std"].float().numpy()
            if int(cfg["diffusion_steps"]) != self.schedule.n:
                from ._mdm import Schedule

                self.schedule = Schedule(int(cfg["diffusion_steps"]))
        except Exception as e:  # noqa: BLE001 - any failure means an unusable file
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ValueError(f"{wpath}: not a readable omnicontrol checkpoint ({type(e).__name__}: {msg})") from None
        was_training = self.model.training if self.model is not None else False
        self.model = model
        self.model.train(was_training)
        self.set_statistics(normalizer, hm, hs)
        self.x0_smooth = float(cfg.get("x0_smooth", 0.0))
        self.training_info = dict(cfg.get("training", {}))
        self.checkpoint_path = str(wpath)

    # ------------------------------------------------------------------ training from scratch
    def pretrain(self, motions, settings, out: str, **kwargs) -> dict:
        """Train on ``motions`` (see :func:`._train.pretrain`); returns the training record."""
        from ._train import pretrain

        return pretrain(self, motions, settings, out, **kwargs)


@hookimpl
def physmodpo_register_generators(register):
    register("omnicontrol", factory=OmniControl, params=OmniControlParams,
             summary="MDM-style diffusion (x0) with a ControlNet-like control branch and spatial guidance; "
                     "text + sparse joint targets")
