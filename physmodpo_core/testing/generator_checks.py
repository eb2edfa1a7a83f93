"""Generator contract checks: cheap (k = 2, 24-frame conditions from real clips), protocol calls only.

One condition carries spatial control (cross setting, density 0.25), one is text only,
so both paths are exercised.
"""

from __future__ import annotations

import numpy as np

from . import check
from .samples import real_motions

#: frames of each check condition
FRAMES = 24
K = 2


def _conditions():
    from ..control import make_conditions

    clips = real_motions(2, FRAMES)
    controlled = make_conditions(clips[:1], density=0.25, max_frames=FRAMES, seed=0)
    text_only = make_conditions(clips[1:], density=0.0, max_frames=FRAMES, seed=0)
    return controlled + text_only


def _same(a, b) -> bool:
    return (a.n_frames == b.n_frames and np.array_equal(a.root_pos, b.root_pos)
            and np.array_equal(a.rotations, b.rotations))


def _batch(plugin):
    """Real motions and their conditions as a DPO batch (the clips themselves)."""
    conds = _conditions()
    return list(real_motions(2, FRAMES)), conds


@check("generator")
def check_sample_shapes_and_fps(plugin, info):
    """K motions per condition, each condition.n_frames long, at the plugin's fps, finite, with ids in meta."""
    conds = _conditions()
    out = plugin.sample(conds, K, 0)
    assert isinstance(out, list) and len(out) == len(conds), f"expected {len(conds)} lists, got {len(out)}"
    for c, row in zip(conds, out):
        assert len(row) == K, f"expected {K} candidates for {c.id!r}, got {len(row)}"
        for j, m in enumerate(row):
            assert m.n_frames == c.n_frames, f"candidate of {m.n_frames} frames for a {c.n_frames}-frame condition"
            assert m.fps == plugin.fps == c.fps, f"fps {m.fps} (plugin {plugin.fps}, condition {c.fps})"
            assert m.skeleton.same_as(plugin.skeleton), "sample on another skeleton than the plugin's"
            assert np.all(np.isfinite(m.positions)), "non-finite joint positions"
            assert m.meta.get("condition_id") == c.id and m.meta.get("candidate") == j, \
                f"meta must hold condition_id and candidate, got {dict(m.meta)}"


@check("generator")
def check_sample_deterministic_per_seed(plugin, info):
    """The same seed gives the same motions; another seed different ones; candidates differ."""
    conds = _conditions()
    a, b, c = plugin.sample(conds, K, 5), plugin.sample(conds, K, 5), plugin.sample(conds, K, 6)
    assert all(_same(x, y) for ra, rb in zip(a, b) for x, y in zip(ra, rb)), "same seed, different motions"
    assert not any(_same(x, y) for ra, rc in zip(a, c) for x, y in zip(ra, rc)), "different seeds, same motions"
    assert not _same(a[0][0], a[0][1]), "the K candidates of a condition are identical"


@check("generator")
def check_draw_noise_deterministic(plugin, info):
    """draw_noise: the same seed gives the same (timesteps, noise), another seed a different draw."""
    import torch

    motions, conds = _batch(plugin)
    t1, n1 = plugin.draw_noise(motions, conds, 3)
    t2, n2 = plugin.draw_noise(motions, conds, 3)
    t3, n3 = plugin.draw_noise(motions, conds, 4)
    assert tuple(t1.shape) == (len(motions),), f"timesteps shape {tuple(t1.shape)}"
    assert n1.shape[0] == len(motions)
    assert torch.equal(t1, t2) and torch.equal(n1, n2), "same seed, different draw"
    assert not torch.equal(n1, n3), "different seeds, same noise"


@check("generator")
def check_denoising_error_shape_finite_differentiable(plugin, info):
    """denoising_error and sft_error: shape (B,), finite, non-negative, differentiable w.r.t. trainable_parameters."""
    import torch

    motions, conds = _batch(plugin)
    t, noise = plugin.draw_noise(motions, conds, 0)
    params = [p for p in plugin.trainable_parameters("all") if p.requires_grad]
    assert params, "trainable_parameters('all') is empty"
    for fn in (plugin.denoising_error, plugin.sft_error):
        e = fn(motions, conds, t, noise)
        assert tuple(e.shape) == (len(motions),), f"{fn.__name__} shape {tuple(e.shape)}"
        assert bool(torch.isfinite(e).all()) and bool((e >= 0).all()), f"{fn.__name__}: {e}"
        grads = torch.autograd.grad(e.sum(), params, allow_unused=True)
        assert any(g is not None and bool(g.abs().sum() > 0) for g in grads), f"{fn.__name__} has no gradient"


@check("generator")
def check_reference_is_a_frozen_snapshot(plugin, info):
    """reference=True equals the model right after snapshot_reference and does not follow later updates."""
    import torch

    motions, conds = _batch(plugin)
    t, noise = plugin.draw_noise(motions, conds, 1)
    params = plugin.trainable_parameters("all")
    saved = [p.detach().clone() for p in params]
    plugin.set_training(False)
    plugin.snapshot_reference()
    try:
        e = plugin.denoising_error(motions, conds, t, noise).detach()
        r = plugin.denoising_error(motions, conds, t, noise, reference=True)
        assert not r.requires_grad, "the reference error must carry no gradient"
        assert torch.allclose(e, r, rtol=1e-5, atol=1e-7), f"reference {r} differs from the model {e}"
        gen = torch.Generator().manual_seed(0)
        with torch.no_grad():
            for p in params:
                p.add_(0.05 * torch.randn(p.shape, generator=gen) * (p.abs().mean() + 1e-3))
        e2 = plugin.denoising_error(motions, conds, t, noise).detach()
        r2 = plugin.denoising_error(motions, conds, t, noise, reference=True)
        assert not torch.allclose(e2, e), "perturbing trainable_parameters did not change the model's error"
        assert torch.equal(r2, r), "the reference changed when the model was updated"
    finally:
        with torch.no_grad():
            for p, s in zip(params, saved):
                p.copy_(s)
        plugin.snapshot_reference()
