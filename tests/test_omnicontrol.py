"""The omnicontrol generator: training, sampling (CFG, text only, spatial guidance), DPO support, persistence, CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from physmodpo_core.control import control_error, make_conditions
from physmodpo_core.data.dataset import load_default
from physmodpo_core.testing.samples import real_motions
from physmodpo_plugins.generators._train import (PretrainSettings, _batch, fit_statistics, geometric_losses,
                                                  loss_on_batch, prepare_clips)
from physmodpo_plugins.generators.omnicontrol import OmniControl, OmniControlParams, default_checkpoint

TINY = dict(checkpoint="none", width=32, layers=1, heads=2, ff=64, control_width=16, control_ff=32, sample_steps=4)


def tiny(**kw) -> OmniControl:
    return OmniControl(OmniControlParams(**{**TINY, **kw}))


@pytest.fixture(scope="module")
def shipped():
    if not default_checkpoint().is_file():
        pytest.fail(f"{default_checkpoint()} is missing: train it with configs/train-omnicontrol.yaml")
    return OmniControl(OmniControlParams(sample_steps=10))


@pytest.fixture(scope="module")
def clips():
    return real_motions(3, 40)


def test_a_few_training_steps_lower_the_loss(tmp_path):
    motions = load_default("train")[:12]
    gen = tiny()
    data = prepare_clips(motions)
    gen.set_statistics(*fit_statistics(data))
    w = np.full(len(data), 1.0 / len(data))
    s = PretrainSettings(steps=60, batch_size=8, lr=3e-3, warmup_steps=5, min_frames=20, max_frames=40)
    rng = np.random.default_rng(123)
    batch = _batch(gen, data, w, rng, s)
    g = torch.Generator().manual_seed(0)
    t = torch.randint(0, 1000, (8,), generator=g)
    noise = torch.randn(batch[0].shape, generator=g)
    with torch.no_grad():
        before = float(loss_on_batch(gen, batch, t, noise))
    rec = gen.pretrain(motions, s, str(tmp_path / "m.safetensors"), progress=False)
    with torch.no_grad():
        after = float(loss_on_batch(gen, batch, t, noise))
    assert after < 0.8 * before, (before, after)
    assert rec["steps"] == 60 and rec["complete"] and np.isfinite(rec["final_loss"])
    cfg = json.loads((tmp_path / "m.json").read_text())
    assert cfg["training"]["steps"] == 60 and cfg["model"]["width"] == 32
    assert not (tmp_path / "m.safetensors.resume").exists()


def _geo_batch(gen):
    motions = load_default("train")[:6]
    data = prepare_clips(motions)
    gen.set_statistics(*fit_statistics(data))
    w = np.full(len(data), 1.0 / len(data))
    return _batch(gen, data, w, np.random.default_rng(5), PretrainSettings(batch_size=4, min_frames=30, max_frames=30))


def test_geometric_losses_vanish_on_the_data_and_see_a_sliding_foot():
    gen = tiny()
    x0, valid, *_, positions = _geo_batch(gen)
    geo = geometric_losses(gen, x0, x0, valid, positions)
    assert float(geo["fk"]) < 1e-6 and float(geo["vel"]) < 1e-3
    planted_speed = float(geo["foot"])  # the data's own planted feet hardly move
    assert planted_speed < 0.1
    # slide the whole body sideways at 1 m/s: every planted foot now moves
    from physmodpo_core.representation import LAYOUT

    mean, std, _, _ = gen._stats_t()
    raw = x0 * std + mean
    raw[..., LAYOUT["root_pos"].start] += torch.arange(x0.shape[1]).float() / gen.fps
    slid = geometric_losses(gen, (raw - mean) / std, x0, valid, positions)
    assert float(slid["foot"]) > planted_speed + 0.8


def test_geometric_loss_weights_add_their_terms():
    gen = tiny()
    batch = _geo_batch(gen)
    g = torch.Generator().manual_seed(0)
    t = torch.randint(0, 1000, (4,), generator=g)
    noise = torch.randn(batch[0].shape, generator=g)
    parts: dict = {}
    with torch.no_grad():
        plain = float(loss_on_batch(gen, batch, t, noise, parts))
        assert set(parts) == {"x0"}
        weighted = tiny(w_fk=1.0, w_vel=0.01, w_foot=0.02)
        weighted.set_statistics(gen.normalizer, gen.hint_mean, gen.hint_std)
        weighted.model.load_state_dict(gen.model.state_dict())
        parts = {}
        total = float(loss_on_batch(weighted, batch, t, noise, parts))
    assert set(parts) == {"x0", "fk", "vel", "foot"}
    assert total == pytest.approx(plain + parts["fk"] + 0.01 * parts["vel"] + 0.02 * parts["foot"], rel=1e-4)
    with pytest.raises(ValueError, match="w_fk"):
        OmniControlParams(w_fk=-1.0)


def test_spatial_guidance_lowers_the_control_error(shipped, clips):
    conds = make_conditions(clips, density=0.25, max_frames=40, seed=1)
    free = OmniControl(OmniControlParams(sample_steps=10, control_scale=0.0))
    err = {}
    for label, gen in (("guided", shipped), ("unguided", free)):
        out = gen.sample(conds, 2, seed=0)
        err[label] = np.mean([control_error(m, c) for row, c in zip(out, conds) for m in row])
    assert err["guided"] < 0.7 * err["unguided"], err


def test_text_only_samples_ignore_controlled_batch_companions(shipped, clips):
    (text_only,) = make_conditions(clips[:1], density=0.0, max_frames=30)
    (controlled,) = make_conditions(clips[1:2], density=0.25, max_frames=30)
    alone = shipped.sample([text_only], 1, seed=4)[0][0]
    mixed = shipped.sample([text_only, controlled], 1, seed=4)
    np.testing.assert_allclose(mixed[0][0].positions, alone.positions, atol=1e-4)
    assert mixed[1][0].meta["condition_id"] == controlled.id


def test_classifier_free_guidance_changes_text_only_samples(clips):
    (c,) = make_conditions(clips[:1], density=0.0, max_frames=30)
    a = OmniControl(OmniControlParams(sample_steps=5, guidance_scale=1.0)).sample([c], 1, 0)[0][0]
    b = OmniControl(OmniControlParams(sample_steps=5, guidance_scale=3.0)).sample([c], 1, 0)[0][0]
    assert np.all(np.isfinite(b.positions)) and np.abs(a.positions - b.positions).max() > 1e-3
    # the unconditional branch really uses the "no text" embedding
    gen = tiny()
    x = torch.randn(1, 10, 223)
    args = (torch.tensor([500]), torch.randn(1, 384))
    valid = torch.ones(1, 10, dtype=torch.bool)
    with torch.no_grad():
        gen.model.null_text.fill_(0.3)
        assert not torch.allclose(gen.model(x, *args, torch.ones(1), valid), gen.model(x, *args, torch.zeros(1), valid))


def test_save_load_round_trip_and_bad_checkpoints(tmp_path, clips):
    gen = tiny(seed=2)
    gen._ensure_statistics()
    with torch.no_grad():
        for p in gen.trainable_parameters("control"):
            p.add_(0.01)  # make the zero-initialised projections non-trivial
    conds = make_conditions(clips, density=0.25, max_frames=30)
    motions = [m.slice(0, 30) for m in clips]
    t, noise = gen.draw_noise(motions, conds, 0)
    e = gen.denoising_error(motions, conds, t, noise)
    gen.save(str(tmp_path / "a.safetensors"))
    again = OmniControl(OmniControlParams(checkpoint=str(tmp_path / "a.safetensors"), sample_steps=4))
    assert torch.equal(again.denoising_error(motions, conds, t, noise), e)
    a, b = gen.sample(conds[:1], 2, 9)[0], again.sample(conds[:1], 2, 9)[0]
    assert all(np.array_equal(x.root_pos, y.root_pos) for x, y in zip(a, b))
    assert json.loads((tmp_path / "a.json").read_text())["format"] == "physmodpo-omnicontrol"
    (tmp_path / "bad.safetensors").write_bytes(b"not a checkpoint")
    for path, needle in ((tmp_path / "bad.safetensors", "not a readable omnicontrol checkpoint"),
                         (tmp_path / "missing.safetensors", "checkpoint not found")):
        with pytest.raises(ValueError, match=needle) as info:
            OmniControl(OmniControlParams(checkpoint=str(path)))
        assert "\n" not in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "a.safetensors", "bad.safetensors"]


def test_parameter_groups_reference_and_bad_inputs(clips):
    gen = tiny()
    ctrl, den, every = (gen.trainable_parameters(s) for s in ("control", "denoiser", "all"))
    assert ctrl and den and {id(p) for p in ctrl}.isdisjoint({id(p) for p in den})
    assert {id(p) for p in ctrl} | {id(p) for p in den} == {id(p) for p in every}
    with pytest.raises(ValueError, match="unknown parameter group 'head'"):
        gen.trainable_parameters("head")
    conds = make_conditions(clips, density=0.0, max_frames=20)
    motions = [m.slice(0, 20) for m in clips]
    t, noise = gen.draw_noise(motions, conds, 0)
    with pytest.raises(ValueError, match="snapshot_reference"):
        gen.denoising_error(motions, conds, t, noise, reference=True)
    with pytest.raises(ValueError, match="noise must have shape"):
        gen.denoising_error(motions, conds, t, noise[:, :, :10])
    with pytest.raises(ValueError, match="k must be >= 1"):
        gen.sample(conds, 0, 0)
    with pytest.raises(ValueError, match="no conditions"):
        gen.sample([], 2, 0)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "physmodpo_cli.main", "train", "generator", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_bad_spec_is_one_line_exit_2(tmp_path):
    r = _cli(str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "no such spec file" in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("generator: {name: omnicontrol, params: {widht: 8}}\n")
    r = _cli(str(bad), "--out", str(tmp_path / "m.safetensors"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "widht" in r.stderr
    assert not (tmp_path / "m.safetensors").exists()


def test_cli_tiny_training_run_writes_a_loadable_checkpoint(tmp_path):
    spec = tmp_path / "tiny.yaml"
    params = ", ".join(f"{k}: {v}" for k, v in TINY.items())
    spec.write_text(f"name: tiny\ngenerator: {{name: omnicontrol, params: {{{params}}}}}\n"
                    "data: {train_split: val, max_frames: 30}\n"
                    "training: {lr: 1.0e-3, batch_size: 2, steps: 3, warmup_steps: 1}\n")
    out = tmp_path / "models" / "tiny.safetensors"
    r = _cli(str(spec), "--out", str(out), "--min-frames", "20", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and out.is_file() and out.with_suffix(".json").is_file()
    gen = OmniControl(OmniControlParams(checkpoint=str(out), sample_steps=2))
    assert gen.training_info["steps"] == 3 and gen.model.config["width"] == 32
    (c,) = make_conditions(real_motions(1, 20), max_frames=20)
    assert gen.sample([c], 1, 0)[0][0].n_frames == 20


def test_guidance_steps_pull_a_perturbed_clip_onto_its_targets():
    """_guide as an optimiser: a real clip shifted by 40 cm and with noisy joints moves back onto
    its own targets; the root-orientation channels are left alone (the root rule)."""
    from physmodpo_core.representation import LAYOUT, decode, encode

    gen = tiny(control_scale=0.05)
    gen._ensure_statistics()
    clip = real_motions(1, 40)[0]
    (c,) = make_conditions([clip], density=0.25, max_frames=40, seed=0)
    f = encode(clip)
    f[:, 0:3] += np.array([0.3, -0.25, 0.05], np.float32)
    f[:, 9:147] += np.random.default_rng(0).normal(0, 0.1, f[:, 9:147].shape).astype(np.float32)
    x0 = torch.from_numpy(gen.normalizer.normalize(f))[None].float()
    _, _, targets, mask = gen._hint([c], 40)
    x1 = gen._guide(x0, targets, mask, 1.0, 20)
    before = control_error(decode(f), c)
    after = control_error(decode(gen.normalizer.denormalize(x1[0].numpy())), c)
    assert before > 0.3 and after < 0.3 * before, (before, after)
    rr = LAYOUT["root_rot"]
    torch.testing.assert_close(x1[..., rr], x0[..., rr])
    # without control nothing moves
    torch.testing.assert_close(gen._guide(x0, targets, torch.zeros_like(mask), 1.0, 5), x0)
