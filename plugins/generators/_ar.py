"""The networks of the ``motionstreamer`` generator: a causal transformer over latents and an
MLP diffusion head with AdaLN, plus their diffusion schedule.

* :class:`CausalTransformer`: tokens ``[text, z_0, z_1, ...]`` (text = projected MiniLM
  embedding, or a learned "no text" vector for classifier-free guidance; latents through a
  linear layer; sinusoidal positions), pre-norm blocks with causal self-attention. Output
  ``h_i`` (at the token before ``z_i``) conditions the prediction of ``z_i``; the output
  after ``z_{L-1}`` carries a learned end-of-motion logit (:attr:`CausalTransformer.stop`).
  :meth:`CausalTransformer.step` runs new tokens against a key/value cache, so streaming
  costs one token per latent.
* :class:`DiffusionHead`: predicts the clean latent ``x0`` from a noised latent ``x_t``,
  the timestep and ``h`` (AdaLN-zero residual MLP blocks: LayerNorm without affine, then
  shift / scale / gate from ``SiLU(emb(t) + proj(h))``).
* :class:`Schedule`: cosine alpha-bar schedule over 1000 steps and DDIM (eta 0) timesteps.

The head predicts x0 (not the noise), so that the per-sample DPO error is
``||x0_theta(x_t, t, h) - x0||^2`` exactly as REFERENCE "Diffusion-DPO" writes it.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["sinusoid", "Schedule", "CausalTransformer", "DiffusionHead", "ARModel"]


def sinusoid(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """(..., dim) sinusoidal embedding of integer positions or timesteps (...)."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    ang = positions.float()[..., None] * freq
    return torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1)


class Schedule:
    """Cosine schedule (Nichol & Dhariwal): alpha_bar over ``n`` steps, betas clipped at 0.999."""

    def __init__(self, n: int = 1000, s: float = 0.008):
        self.n = int(n)
        u = np.arange(self.n + 1, dtype=np.float64) / self.n
        f = np.cos((u + s) / (1 + s) * math.pi / 2) ** 2
        ab = f[1:] / f[0]
        betas = np.clip(1 - ab / np.concatenate([[1.0], ab[:-1]]), 0, 0.999)
        self.alpha_bar = torch.tensor(np.cumprod(1 - betas), dtype=torch.float32)

    def ab(self, t: torch.Tensor) -> torch.Tensor:
        """alpha_bar at integer timesteps (any shape); t < 0 gives 1 (clean)."""
        t = torch.as_tensor(t, dtype=torch.long)
        out = self.alpha_bar[t.clamp(0, self.n - 1)]
        return torch.where(t < 0, torch.ones_like(out), out)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Noised x0 (..., D) at per-row timesteps t (...)."""
        a = self.ab(t).to(x0.dtype)[..., None]
        return a.sqrt() * x0 + (1 - a).sqrt() * noise

    def ddim_timesteps(self, steps: int) -> list[int]:
        steps = max(1, min(int(steps), self.n))
        ts = np.unique(np.round(np.linspace(0, self.n - 1, steps)).astype(int))[::-1]
        return [int(t) for t in ts]


# ---------------------------------------------------------------------------------------------- transformer
class Block(nn.Module):
    def __init__(self, width: int, heads: int, ff: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.n1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.n2 = nn.LayerNorm(width)
        self.ff = nn.Sequential(nn.Linear(width, ff), nn.GELU(), nn.Linear(ff, width))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, cache: tuple | None = None):
        """x (B, n, W) new tokens; cache (k, v) of earlier tokens or None. Returns (out, (k, v))."""
        b, n, w = x.shape
        q, k, v = self.qkv(self.n1(x)).view(b, n, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        if cache is not None:
            k = torch.cat([cache[0], k], dim=2)
            v = torch.cat([cache[1], v], dim=2)
        m = k.shape[2]
        if n == 1:
            att = F.scaled_dot_product_attention(q, k, v)
        elif m == n:
            att = F.scaled_dot_product_attention(q, k, v, is_causal=True)
        else:  # several new tokens after a cache: causal among themselves, all of the cache visible
            mask = torch.ones(n, m, dtype=torch.bool).tril(m - n)
            att = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        att = att.transpose(1, 2).reshape(b, n, w)
        x = x + self.drop(self.proj(att))
        x = x + self.drop(self.ff(self.n2(x)))
        return x, (k, v)


class CausalTransformer(nn.Module):
    def __init__(self, latent_dim: int = 16, text_dim: int = 384, width: int = 256, layers: int = 4, heads: int = 4,
                 ff: int = 512, dropout: float = 0.1):
        super().__init__()
        self.width = width
        self.text_in = nn.Linear(text_dim, width)
        self.null_text = nn.Parameter(torch.zeros(width))
        self.z_in = nn.Linear(latent_dim, width)
        self.blocks = nn.ModuleList([Block(width, heads, ff, dropout) for _ in range(layers)])
        self.norm = nn.LayerNorm(width)
        self.stop = nn.Linear(width, 1)

    def text_token(self, text: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        k = keep.to(text.dtype)[:, None]
        return k * self.text_in(text) + (1 - k) * self.null_text

    def embed(self, z: torch.Tensor, start: int) -> torch.Tensor:
        """Input embedding of latents z (B, n, 16) at sequence positions start+1 .. start+n."""
        pos = torch.arange(start + 1, start + 1 + z.shape[1])
        return self.z_in(z) + sinusoid(pos, self.width)

    def forward(self, text: torch.Tensor, keep: torch.Tensor, z_in: torch.Tensor) -> torch.Tensor:
        """h (B, n+1, W) for tokens [text, z_in_0 .. z_in_{n-1}] (z_in (B, n, 16), may be empty)."""
        tok = self.text_token(text, keep)[:, None] + sinusoid(torch.zeros(1), self.width)
        x = torch.cat([tok, self.embed(z_in, 0)], dim=1) if z_in.shape[1] else tok
        for blk in self.blocks:
            x, _ = blk(x)
        return self.norm(x)

    def step(self, x: torch.Tensor, cache: list | None) -> tuple[torch.Tensor, list]:
        """Run new, already embedded tokens x (B, n, W) against a cache; returns (h (B, n, W), cache)."""
        new = []
        for i, blk in enumerate(self.blocks):
            x, kv = blk(x, None if cache is None else cache[i])
            new.append(kv)
        return self.norm(x), new


# ---------------------------------------------------------------------------------------------- diffusion head
class AdaBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.mod = nn.Linear(width, 3 * width)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)

    def forward(self, x, c):
        shift, scale, gate = self.mod(c).chunk(3, dim=-1)
        return x + gate * self.mlp(self.norm(x) * (1 + scale) + shift)


class DiffusionHead(nn.Module):
    def __init__(self, latent_dim: int = 16, cond_dim: int = 256, width: int = 256, blocks: int = 3):
        super().__init__()
        self.width = width
        self.x_in = nn.Linear(latent_dim, width)
        self.t_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.c_in = nn.Linear(cond_dim, width)
        self.blocks = nn.ModuleList([AdaBlock(width) for _ in range(blocks)])
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.final_mod = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, latent_dim)
        nn.init.zeros_(self.final_mod.weight)
        nn.init.zeros_(self.final_mod.bias)

    def cond(self, h: torch.Tensor) -> torch.Tensor:
        """The part of the AdaLN conditioning that does not depend on t (computed once per latent)."""
        return self.c_in(h)

    def t_embed(self, t: torch.Tensor) -> torch.Tensor:
        """Timestep embedding (..., width) of integer timesteps (...)."""
        return self.t_mlp(sinusoid(t, self.width))

    def forward(self, x_t: torch.Tensor, t: torch.Tensor | None, h: torch.Tensor | None = None,
                hc: torch.Tensor | None = None, temb: torch.Tensor | None = None) -> torch.Tensor:
        """x0 prediction (..., 16) from x_t (..., 16), t (...) and h (..., W).

        ``hc = cond(h)`` and ``temb = t_embed(t)`` may be passed precomputed (sampling reuses them).
        """
        te = self.t_embed(t) if temb is None else temb
        c = F.silu(te + (self.c_in(h) if hc is None else hc))
        x = self.x_in(x_t)
        for blk in self.blocks:
            x = blk(x, c)
        shift, scale = self.final_mod(c).chunk(2, dim=-1)
        return self.out(self.norm(x) * (1 + scale) + shift)


    def precompute(self, temb: torch.Tensor, hc: torch.Tensor) -> list:
        """All AdaLN modulations for S timesteps (temb (S, W)) and B rows (hc (B, W)) at once.

        Returns per block ``(shift, scale, gate)`` and for the output ``(shift, scale)``, each
        (S, B, W); :meth:`fast` then runs one denoising step with them (sampling only).
        """
        c = F.silu(temb[:, None] + hc[None])
        mods = [blk.mod(c).chunk(3, dim=-1) for blk in self.blocks]
        mods.append(self.final_mod(c).chunk(2, dim=-1))
        return mods

    def fast(self, x_t: torch.Tensor, i: int, mods: list) -> torch.Tensor:
        """x0 prediction (B, 16) at step ``i`` of the modulations from :meth:`precompute`."""
        x = self.x_in(x_t)
        for blk, (shift, scale, gate) in zip(self.blocks, mods):
            x = x + gate[i] * blk.mlp(blk.norm(x) * (1 + scale[i]) + shift[i])
        shift, scale = mods[-1]
        return self.out(self.norm(x) * (1 + scale[i]) + shift[i])


class ARModel(nn.Module):
    """Transformer + head (the trainable part of the generator; the TAE stays outside and frozen)."""

    def __init__(self, latent_dim: int = 16, text_dim: int = 384, width: int = 256, layers: int = 4, heads: int = 4,
                 ff: int = 512, dropout: float = 0.1, head_width: int = 256, head_blocks: int = 3):
        super().__init__()
        self.config = dict(latent_dim=latent_dim, text_dim=text_dim, width=width, layers=layers, heads=heads, ff=ff,
                           dropout=dropout, head_width=head_width, head_blocks=head_blocks)
        self.transformer = CausalTransformer(latent_dim, text_dim, width, layers, heads, ff, dropout)
        self.head = DiffusionHead(latent_dim, width, head_width, head_blocks)
