"""The motionstreamer generator: sampling length and determinism, streaming with a text switch,
DPO support (noise, errors, head-only selection, reference), save/load and a tiny training run."""

import json

import numpy as np
import pytest
import torch

from physmodpo_core.data.dataset import load_default
from physmodpo_core.types import Condition
from physmodpo_plugins.generators.motionstreamer import (MotionStreamer, MotionStreamerParams, default_checkpoint,
                                                         stream)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def gen():
    # the shipped checkpoint, with few DDIM steps to keep the tests fast
    return MotionStreamer(MotionStreamerParams(sample_steps=6))


def _conds():
    return [Condition("a person walks forward", 37, id="walk"), Condition("a person bows politely", 9, id="bow"),
            Condition("a person jumps", 1, id="one")]


def test_sample_gives_exact_lengths_and_is_deterministic(gen):
    conds = _conds()
    a = gen.sample(conds, 2, seed=3)
    assert [[m.n_frames for m in row] for row in a] == [[37, 37], [9, 9], [1, 1]]
    assert all(m.fps == 30.0 and np.all(np.isfinite(m.positions)) for row in a for m in row)
    b = gen.sample(conds, 2, seed=3)
    for ra, rb in zip(a, b):
        for x, y in zip(ra, rb):
            assert np.array_equal(x.root_pos, y.root_pos) and np.array_equal(x.rotations, y.rotations)
    c = gen.sample(conds, 2, seed=4)
    assert not np.allclose(a[0][0].root_pos, c[0][0].root_pos)
    assert not np.allclose(a[0][0].root_pos, a[0][1].root_pos)  # candidates differ
    # a candidate does not depend on what else shares its batch
    d = gen.sample(conds[:1], 2, seed=3)
    assert np.allclose(d[0][1].root_pos, a[0][1].root_pos, atol=1e-4)


def test_sample_rejects_bad_input(gen):
    with pytest.raises(ValueError, match="k must be"):
        gen.sample(_conds(), 0, seed=0)
    with pytest.raises(ValueError, match="no conditions"):
        gen.sample([], 1, seed=0)
    with pytest.raises(ValueError, match="at most"):
        gen.sample([Condition("a person walks", 5000)], 1, seed=0)


def test_stream_yields_frames_before_the_end_and_switches_text(gen):
    it = gen.stream("a person walks forward", seed=1, n_frames=30, new_text="a person jumps", new_text_at=13)
    first = next(it)  # the first frames arrive while the rest is not generated yet
    assert first.n_frames == 4 and first.meta["start"] == 0
    rest = list(it)
    chunks = [first] + rest
    assert sum(c.n_frames for c in chunks) == 30
    assert [c.meta["start"] for c in chunks] == list(range(0, 30, 4))
    texts = [c.meta["text"] for c in chunks]
    assert texts[:4] == ["a person walks forward"] * 4 and set(texts[4:]) == {"a person jumps"}
    # the stream is continuous: no jump of the root between chunks
    root = np.concatenate([c.root_pos for c in chunks])
    assert np.max(np.linalg.norm(np.diff(root, axis=0), axis=1)) < 0.2
    # without a switch, the streamed frames equal the generator's own decode of the same latents
    same = list(gen.stream("a person walks forward", seed=1, n_frames=30))
    assert np.allclose(np.concatenate([c.root_pos for c in same])[:12], root[:12], atol=1e-4)


def test_stream_without_length_ends_by_itself(gen):
    chunks = list(stream("a person waves", 0, generator=gen, max_seconds=2.0))
    assert 1 <= len(chunks) <= 15
    with pytest.raises(ValueError, match="come together"):
        list(gen.stream("a person waves", 0, new_text="x"))


def _real_pairs(n=3):
    clips = load_default("test")[:n]
    conds = [Condition(m.meta["captions"][0], m.n_frames, id=m.name) for m in clips]
    return clips, conds


def test_draw_noise_and_denoising_error(gen):
    motions, conds = _real_pairs()
    t, eps = gen.draw_noise(motions, conds, seed=7)
    lat = max(-(-m.n_frames // 4) for m in motions)
    assert t.shape == (3,) and eps.shape == (3, lat, 16)
    t2, eps2 = gen.draw_noise(motions, conds, seed=7)
    assert torch.equal(t, t2) and torch.equal(eps, eps2)
    gen.snapshot_reference()
    with torch.no_grad():
        e = gen.denoising_error(motions, conds, t, eps)
        r = gen.denoising_error(motions, conds, t, eps, reference=True)
        s = gen.sft_error(motions, conds, t, eps)
    assert e.shape == (3,) and torch.allclose(e, r) and bool(torch.all(e > 0))
    assert s.shape == (3,) and bool(torch.all(torch.isfinite(s)))
    # per-latent timesteps are accepted too; equal ones give the same error
    assert torch.allclose(gen.denoising_error(motions, conds, t[:, None].expand(3, lat), eps).detach(), e)
    with pytest.raises(ValueError, match="timesteps must have shape"):
        gen.denoising_error(motions, conds, t[:2], eps)
    with pytest.raises(ValueError, match="noise must have shape"):
        gen.denoising_error(motions, conds, t, eps[..., :8])


def test_head_only_selection_freezes_the_rest_and_reference_stays(gen):
    motions, conds = _real_pairs(2)
    t, eps = gen.draw_noise(motions, conds, seed=1)
    gen.snapshot_reference()
    head = gen.trainable_parameters("head")
    assert {id(p) for p in head} == {id(p) for p in gen.model.head.parameters()}
    assert not any(p.requires_grad for p in gen.model.transformer.parameters())
    gen.model.zero_grad(set_to_none=True)
    gen.set_training(True)
    try:
        assert gen.model.head.training and not gen.model.transformer.training
        gen.denoising_error(motions, conds, t, eps).sum().backward()
    finally:
        gen.set_training(False)
    assert all(p.grad is not None for p in head if p.requires_grad)
    assert all(p.grad is None for p in gen.model.transformer.parameters())
    with torch.no_grad():
        before = gen.denoising_error(motions, conds, t, eps, reference=True)
        for p in head:
            p.add_(0.01 * torch.randn_like(p))
        after_ref = gen.denoising_error(motions, conds, t, eps, reference=True)
        moved = gen.denoising_error(motions, conds, t, eps)
    assert torch.allclose(before, after_ref) and not torch.allclose(moved, after_ref)
    assert len(gen.trainable_parameters("all")) == len(list(gen.model.parameters()))
    assert all(p.requires_grad for p in gen.model.parameters())
    with pytest.raises(ValueError, match="unknown parameter group 'decoder'"):
        gen.trainable_parameters("decoder")
    gen.load(str(default_checkpoint()))  # undo the perturbation for the other tests


def test_save_load_round_trip(gen, tmp_path):
    path = tmp_path / "ms.safetensors"
    gen.save(str(path))
    cfg = json.loads(path.with_suffix(".json").read_text())
    assert cfg["format"].startswith("physmodpo-motionstreamer") and "sha256" in cfg
    other = MotionStreamer(MotionStreamerParams(checkpoint=str(path), sample_steps=6))
    c = [Condition("a person turns around", 21, id="t")]
    a, b = gen.sample(c, 2, seed=5), other.sample(c, 2, seed=5)
    assert np.allclose(a[0][1].root_pos, b[0][1].root_pos) and np.allclose(a[0][1].rotations, b[0][1].rotations)
    with pytest.raises(ValueError, match="no motionstreamer checkpoint"):
        MotionStreamer(MotionStreamerParams(checkpoint=str(tmp_path / "nothing.safetensors")))
    path.write_bytes(b"damaged")
    with pytest.raises(ValueError, match="corrupt"):
        other.load(str(path))


def test_tiny_training_run_lowers_its_loss(tmp_path):
    from physmodpo_plugins.generators._ms_train import MSTrainSettings

    g = MotionStreamer(MotionStreamerParams(checkpoint="none", width=32, layers=1, heads=2, ff=64, head_width=32,
                                            head_blocks=1, sample_steps=4, two_forward_steps=2))
    clips = load_default("train")[:12]
    rec = g.pretrain(clips, MSTrainSettings(steps=60, batch_size=8, lr=3e-3, warmup_steps=5, max_frames=128),
                     str(tmp_path / "tiny.safetensors"), progress=False)
    h = rec["history"]
    first = np.mean([r["diffusion"] for r in h[:2]])
    last = np.mean([r["diffusion"] for r in h[-2:]])
    assert last < first, (first, last)
    assert (tmp_path / "tiny.json").is_file() and rec["steps"] == 60
    g2 = MotionStreamer(MotionStreamerParams(checkpoint=str(tmp_path / "tiny.safetensors"), sample_steps=4))
    assert g2.training_info["steps"] == 60
