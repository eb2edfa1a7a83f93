"""Torch modules of the two text-motion evaluators (see :mod:`physmodpo_core.evaluator`).

* :class:`TransformerMotionEncoder` ("reward", TMR-like): a linear projection of the
  per-frame features, sinusoidal time encoding, a learned summary token prepended
  to the sequence, a pre-norm transformer encoder with key-padding masks; the
  summary token's output is projected to the latent.
* :class:`ConvGRUMotionEncoder` ("judge", after the T2M evaluator of Guo et al.):
  two strided 1-D convolutions (temporal down-sampling by 4) and a bidirectional
  GRU over the real (unpadded) steps; the last forward and first backward hidden
  states are concatenated and projected.
* :class:`TextHead`: an MLP on frozen 384-d MiniLM sentence embeddings.

Every module maps to an L2-normalised latent. All sizes come from a plain dict
(``config``) so that a checkpoint's JSON fully describes its architecture.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

__all__ = ["TransformerMotionEncoder", "ConvGRUMotionEncoder", "TextHead", "build_motion_encoder",
           "ARCHITECTURES"]


def _sinusoid(t: int, d: int, device=None) -> torch.Tensor:
    pos = torch.arange(t, dtype=torch.float32, device=device)[:, None]
    i = torch.arange(0, d, 2, dtype=torch.float32, device=device)
    ang = pos / torch.pow(10000.0, i / d)
    pe = torch.zeros(t, d, device=device)
    pe[:, 0::2] = torch.sin(ang)
    pe[:, 1::2] = torch.cos(ang[:, : d // 2])
    return pe


class TransformerMotionEncoder(nn.Module):
    """(B, T, F) features + (B, T) bool validity mask -> (B, dim) unit vectors."""

    def __init__(self, in_dim: int, dim: int, d_model: int = 128, layers: int = 3, heads: int = 4,
                 ff: int = 256, dropout: float = 0.1) -> None:
        super().__init__()
        self.inp = nn.Linear(in_dim, d_model)
        self.summary = nn.Parameter(torch.randn(1, 1, d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, batch_first=True, norm_first=True,
                                           activation="gelu")
        self.encoder = nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d_model)
        self.out = nn.Linear(d_model, dim)
        self.d_model = d_model

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        h = self.inp(x) + _sinusoid(t, self.d_model, x.device)[None]
        h = torch.cat([self.summary.expand(b, 1, -1), h], dim=1)
        pad = torch.cat([torch.zeros(b, 1, dtype=torch.bool, device=x.device), ~valid], dim=1)
        h = self.encoder(h, src_key_padding_mask=pad)
        return F.normalize(self.out(self.norm(h[:, 0])), dim=-1)


class ConvGRUMotionEncoder(nn.Module):
    """Strided conv front end (x1/4 in time) + bidirectional GRU; masks through packing."""

    def __init__(self, in_dim: int, dim: int, hidden: int = 128, conv: int = 128, dropout: float = 0.1) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(in_dim, conv, kernel_size=3, stride=2, padding=1)
        self.conv2 = nn.Conv1d(conv, conv, kernel_size=3, stride=2, padding=1)
        self.drop = nn.Dropout(dropout)
        self.gru = nn.GRU(conv, hidden, batch_first=True, bidirectional=True)
        self.out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.LayerNorm(hidden), nn.LeakyReLU(0.2),
                                 nn.Linear(hidden, dim))

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        lengths = valid.sum(1)
        h = x.masked_fill(~valid[..., None], 0.0).transpose(1, 2)
        h = self.drop(F.leaky_relu(self.conv1(h), 0.2))
        # a length-T sequence becomes ceil(T/2) then ceil(ceil(T/2)/2) steps; zero the steps past
        # the real length after each conv so that a padded sequence encodes exactly like a lone one
        l1 = torch.div(lengths + 1, 2, rounding_mode="floor")
        h = h * (torch.arange(h.shape[2], device=h.device)[None] < l1[:, None])[:, None].to(h.dtype)
        h = self.drop(F.leaky_relu(self.conv2(h), 0.2)).transpose(1, 2)
        lengths = torch.div(l1 + 1, 2, rounding_mode="floor").clamp(min=1, max=h.shape[1])
        packed = nn.utils.rnn.pack_padded_sequence(h, lengths.cpu(), batch_first=True, enforce_sorted=False)
        _, hn = self.gru(packed)  # (2, B, hidden): forward's last step, backward's first step
        return F.normalize(self.out(torch.cat([hn[0], hn[1]], dim=-1)), dim=-1)


class TextHead(nn.Module):
    """(B, 384) frozen sentence embeddings -> (B, dim) unit vectors."""

    def __init__(self, in_dim: int, dim: int, hidden: int = 256, dropout: float = 0.1) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden), nn.LayerNorm(hidden), nn.GELU(), nn.Dropout(dropout),
                                 nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, e: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(e), dim=-1)


ARCHITECTURES = ("transformer", "convgru")


def build_motion_encoder(arch: str, in_dim: int, dim: int, params: dict) -> nn.Module:
    if arch == "transformer":
        return TransformerMotionEncoder(in_dim, dim, **params)
    if arch == "convgru":
        return ConvGRUMotionEncoder(in_dim, dim, **params)
    raise ValueError(f"unknown evaluator architecture {arch!r} (known: {', '.join(ARCHITECTURES)})")


def info_nce(m: torch.Tensor, t: torch.Tensor, negative_mask: torch.Tensor, temperature: float) -> torch.Tensor:
    """Symmetric InfoNCE on unit vectors; ``negative_mask[i, j]`` True removes pair (i, j), i != j."""
    logits = m @ t.T / temperature
    logits = logits.masked_fill(negative_mask, -math.inf)
    target = torch.arange(len(m), device=m.device)
    return 0.5 * (F.cross_entropy(logits, target) + F.cross_entropy(logits.T, target))
