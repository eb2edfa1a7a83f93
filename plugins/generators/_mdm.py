"""MDM-style denoiser with a ControlNet-like control branch, the diffusion schedule and DDIM.

The denoiser predicts the clean, normalised features x0 (223-d, see
:mod:`physmodpo_core.representation`) from a noisy x_t, the timestep, a sentence
embedding and optionally a spatial hint:

* main branch: frames grouped in tokens of ``patch`` consecutive frames (2 by default:
  half the sequence length, a quarter of the attention cost, for a CPU budget), a linear
  input projection + sinusoidal token positions; one condition
  token (timestep embedding + projected text, or a learned "no text" embedding for
  classifier-free guidance) in front; pre-norm transformer encoder layers with a
  key-padding mask for variable lengths; a linear output head;
* control branch (ControlNet-like, as in OmniControl): a narrower transformer over the
  noisy input plus the hint (normalised target positions and the mask, per joint);
  after every main layer its output joins the main hidden states through a
  zero-initialised projection, so an untrained branch leaves the denoiser unchanged.
  The residual is multiplied by a per-sample "has control" flag: a text-only sample
  is denoised by the main branch alone, whatever else shares its batch.

The output is an x0 estimate with a learned, timestep-gated skip connection,
``x0 = g(t) * x_t + F(x_t, t, c)`` (g a per-feature sigmoid of the timestep). Grouping
2 frames x 223 features into a 192-wide token is a bottleneck: a plain x0 head cannot
copy a nearly clean input through it (its samples jittered at ~100x the real jerk after
600 CPU steps), and the fixed skip ``sqrt(alpha_bar_t) x_t`` (EDM / v-prediction) leaves
the noise for the bottlenecked network to cancel (its samples stayed noise). The gate
learns, per feature and noise level, how much of the input to pass through (1 at low
noise, 0 at high noise). The loss and the DPO error are the MSE of this x0 estimate.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

N_JOINTS = 24
HINT_DIM = N_JOINTS * 4  # per joint: normalised (x, y, z) and the mask flag


def sinusoid(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """(..., dim) sinusoidal embedding of (...) positions (frames or timesteps)."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32, device=positions.device) / half)
    ang = positions.float()[..., None] * freq
    out = torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)
    if dim % 2:
        out = torch.cat([out, torch.zeros_like(out[..., :1])], dim=-1)
    return out


def _layers(n: int, width: int, heads: int, ff: int, dropout: float) -> nn.ModuleList:
    return nn.ModuleList([
        nn.TransformerEncoderLayer(width, heads, ff, dropout, activation="gelu", batch_first=True, norm_first=True)
        for _ in range(n)])


class ControlDenoiser(nn.Module):
    """x0 predictor; see the module docstring. Sizes are in :attr:`config`."""

    def __init__(self, feature_dim: int = 223, text_dim: int = 384, width: int = 256, layers: int = 4,
                 heads: int = 4, ff: int = 512, control_width: int = 96, control_heads: int = 4,
                 control_ff: int = 192, dropout: float = 0.1, patch: int = 2, diffusion_steps: int = 1000):
        super().__init__()
        self.config = dict(feature_dim=feature_dim, text_dim=text_dim, width=width, layers=layers, heads=heads,
                           ff=ff, control_width=control_width, control_heads=control_heads, control_ff=control_ff,
                           dropout=dropout, patch=patch, diffusion_steps=diffusion_steps)  # (kept for the record)
        # learned per-feature skip gate g(t) (see the module docstring); starts near 0 = plain x0 head
        self.skip_gate = nn.Linear(width, feature_dim)
        nn.init.zeros_(self.skip_gate.weight)
        nn.init.constant_(self.skip_gate.bias, -3.0)
        self.width, self.cwidth, self.patch = width, control_width, int(patch)
        # main branch
        self.x_in = nn.Linear(feature_dim * patch, width)
        self.t_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.text_in = nn.Linear(text_dim, width)
        self.null_text = nn.Parameter(torch.zeros(width))
        self.layers = _layers(layers, width, heads, ff, dropout)
        self.norm_out = nn.LayerNorm(width)
        self.x_out = nn.Linear(width, feature_dim * patch)
        # control branch
        self.c_x_in = nn.Linear(feature_dim * patch, control_width)
        self.c_hint_in = nn.Sequential(nn.Linear(HINT_DIM * patch, control_width), nn.SiLU(),
                                       nn.Linear(control_width, control_width))
        self.c_cond_in = nn.Linear(width, control_width)
        self.c_layers = _layers(layers, control_width, control_heads, control_ff, dropout)
        self.c_zero = nn.ModuleList([nn.Linear(control_width, width) for _ in range(layers)])
        for z in self.c_zero:
            nn.init.zeros_(z.weight)
            nn.init.zeros_(z.bias)

    # ------------------------------------------------------------------ groups
    def control_parameters(self) -> list[nn.Parameter]:
        mods = [self.c_x_in, self.c_hint_in, self.c_cond_in, self.c_layers, self.c_zero]
        return [p for m in mods for p in m.parameters()]

    def denoiser_parameters(self) -> list[nn.Parameter]:
        ids = {id(p) for p in self.control_parameters()}
        return [p for p in self.parameters() if id(p) not in ids]

    # ------------------------------------------------------------------ forward
    def forward(self, x_t: torch.Tensor, t: torch.Tensor, text: torch.Tensor, text_keep: torch.Tensor,
                valid: torch.Tensor, hint: torch.Tensor | None = None,
                has_control: torch.Tensor | None = None) -> torch.Tensor:
        """Predict x0.

        Args:
            x_t: (B, T, D) noisy normalised features.
            t: (B,) integer timesteps.
            text: (B, text_dim) sentence embeddings.
            text_keep: (B,) 1 to use the text, 0 for the unconditional ("no text") embedding.
            valid: (B, T) bool, True on real frames.
            hint: (B, T, HINT_DIM) or None (no control anywhere in the batch).
            has_control: (B,) 0/1; samples with 0 get no control residual.
        """
        b, n0, d = x_t.shape
        x_in = x_t
        p = self.patch
        n = -(-n0 // p)  # tokens: p consecutive frames each
        if n * p != n0:
            extra = n * p - n0
            x_t = torch.cat([x_t, x_t.new_zeros(b, extra, d)], dim=1)
            valid = torch.cat([valid, valid.new_zeros(b, extra)], dim=1)
            if hint is not None:
                hint = torch.cat([hint, hint.new_zeros(b, extra, hint.shape[-1])], dim=1)
        x_t = x_t.reshape(b, n, p * d)
        tok_valid = valid.reshape(b, n, p).any(-1)
        frames = torch.arange(n, device=x_t.device)
        keep = text_keep.to(x_t.dtype)[:, None]
        cond = self.t_mlp(sinusoid(t, self.width)) + keep * self.text_in(text) + (1 - keep) * self.null_text
        pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=x_t.device), ~tok_valid], dim=1)
        h = torch.cat([cond[:, None], self.x_in(x_t) + sinusoid(frames, self.width)], dim=1)
        use_control = hint is not None and has_control is not None and bool(has_control.any())
        if use_control:
            flag = has_control.to(x_t.dtype)[:, None, None]
            c = torch.cat([self.c_cond_in(cond)[:, None],
                           self.c_x_in(x_t) + self.c_hint_in(hint.reshape(b, n, -1)) + sinusoid(frames, self.cwidth)],
                          dim=1)
        for i, layer in enumerate(self.layers):
            h = layer(h, src_key_padding_mask=pad)
            if use_control:
                c = self.c_layers[i](c, src_key_padding_mask=pad)
                h = h + flag * self.c_zero[i](c)
        f = self.x_out(self.norm_out(h[:, 1:])).reshape(b, n * p, d)[:, :n0]
        gate = torch.sigmoid(self.skip_gate(self.t_mlp[0](sinusoid(t, self.width))))[:, None, :]
        return gate * x_in + f


class Schedule:
    """Cosine noise schedule (Nichol & Dhariwal) over ``n`` discrete timesteps."""

    def __init__(self, n: int = 1000, s: float = 0.008):
        self.n = int(n)
        u = np.arange(self.n + 1, dtype=np.float64) / self.n
        f = np.cos((u + s) / (1 + s) * np.pi / 2) ** 2
        alpha_bar = f[1:] / f[0]
        # clip as the public implementations do (betas <= 0.999)
        betas = np.clip(1 - alpha_bar / np.concatenate([[1.0], alpha_bar[:-1]]), 0, 0.999)
        self.alpha_bar = torch.tensor(np.cumprod(1 - betas), dtype=torch.float32)

    def ab(self, t: torch.Tensor) -> torch.Tensor:
        """alpha_bar at integer timesteps t (any shape); t = -1 gives 1 (clean)."""
        t = torch.as_tensor(t, dtype=torch.long)
        out = self.alpha_bar[t.clamp_min(0)]
        return torch.where(t < 0, torch.ones_like(out), out)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        a = self.ab(t).to(x0.dtype).view(-1, *([1] * (x0.dim() - 1)))
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def ddim_timesteps(self, steps: int) -> list[int]:
        """Decreasing timesteps from n-1 to 0, ``steps`` of them (distinct)."""
        steps = max(1, min(int(steps), self.n))
        ts = np.unique(np.round(np.linspace(0, self.n - 1, steps)).astype(int))[::-1]
        return [int(t) for t in ts]


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
