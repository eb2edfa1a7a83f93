"""The causal temporal autoencoder behind motionstreamer: causality, exact streaming decode,
reconstruction of real test clips with the shipped checkpoint, checkpoints and training."""

import json

import numpy as np
import pytest
import torch

from physmodpo_core.data.dataset import load_default
from physmodpo_plugins.generators._tae import (DOWN, CausalTAE, canonical_features, default_tae_path, evaluate_tae,
                                               from_internal, load_tae, to_internal, train_tae)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def tae():
    return load_tae()


def test_encoder_is_causal_latent_j_sees_frames_up_to_4j_plus_3(tae):
    f = canonical_features(load_default("test")[0])[:64]
    z, _ = tae.latents_from_features([f])
    for j in (3, 9):
        g = f.copy()
        g[4 * j + 4:] += np.random.default_rng(j).normal(0, 0.5, g[4 * j + 4:].shape).astype(np.float32)
        z2, _ = tae.latents_from_features([g])
        assert torch.allclose(z[0, :j + 1], z2[0, :j + 1], atol=1e-5), j
        assert not torch.allclose(z[0, j + 1:], z2[0, j + 1:], atol=1e-4)


def test_decoder_is_causal_and_sliding_window_decode_is_exact(tae):
    f = canonical_features(load_default("test")[1])[:128]
    z, _ = tae.latents_from_features([f])
    full = tae.features_from_latents(z)[0]
    z2 = z.clone()
    z2[0, 20:] += 1.0
    changed = tae.features_from_latents(z2)[0]
    assert np.allclose(full[:80], changed[:80], atol=1e-5)
    assert not np.allclose(full[80:84], changed[80:84], atol=1e-3)
    prev = np.zeros((1, 2), np.float32)
    for j in range(z.shape[1]):
        chunk = tae.decode_last(z[:, :j + 1], prev)[0]
        assert np.allclose(chunk, full[4 * j:4 * j + 4], atol=2e-4), j
        prev = chunk[-1:, 0:2]


def test_internal_root_steps_round_trip():
    x = np.random.default_rng(0).normal(size=(2, 9, 223)).astype(np.float32)
    assert np.allclose(from_internal(to_internal(x)), x, atol=1e-5)
    assert torch.allclose(from_internal(to_internal(torch.from_numpy(x))), torch.from_numpy(x), atol=1e-5)


def test_shipped_checkpoint_reconstructs_test_clips(tae):
    clips = load_default("test")[:8]
    res = evaluate_tae(tae, clips)
    # whole test split when the checkpoint was trained (tae.json "test"): 14.6 cm global (the summed
    # root steps drift over long clips), 4.4 cm root-relative
    assert res["root_relative_mpjpe_m"] < 0.06 and res["mpjpe_m"] < 0.20, res
    cfg = json.loads(default_tae_path().with_suffix(".json").read_text())
    assert cfg["test"]["root_relative_mpjpe_m"] < 0.06 and cfg["test"]["mpjpe_m"] < 0.20
    assert cfg["net"]["latent_dim"] == 16 and cfg["down"] == DOWN


def test_shipped_decoder_is_not_jittery(tae):
    from physmodpo_core.metrics import jerk
    from physmodpo_core.representation import decode

    real, rec = [], []
    for m in load_default("test")[:8]:
        f = canonical_features(m.slice(0, min(m.n_frames, 196)))
        z, _ = tae.latents_from_features([f])
        real.append(jerk(decode(f).positions, 30.0))
        rec.append(jerk(decode(tae.features_from_latents(z)[0, :len(f)]).positions, 30.0))
    # before the decoder's smoothing fine-tune the reconstructions had 2.5x the real jerk
    assert np.mean(rec) < 1.3 * np.mean(real), (np.mean(rec), np.mean(real))


def test_any_length_gives_ceil_t_over_4_latents(tae):
    f = canonical_features(load_default("test")[2])
    for n in (1, 4, 5, 23):
        z, valid = tae.latents_from_features([f[:n]])
        assert z.shape == (1, -(-n // 4), 16) and bool(valid.all())
        assert tae.features_from_latents(z).shape == (1, 4 * z.shape[1], 223)


def test_bad_checkpoints_are_one_line_errors(tmp_path):
    with pytest.raises(ValueError, match="no TAE checkpoint"):
        load_tae(tmp_path / "missing.safetensors")
    (tmp_path / "x.safetensors").write_bytes(b"not a file")
    (tmp_path / "x.json").write_text("{\"format\": \"something-else\"}")
    with pytest.raises(ValueError, match="not a TAE config"):
        load_tae(tmp_path / "x.safetensors")


def test_causal_conv_stack_of_an_untrained_net_is_causal():
    torch.manual_seed(0)
    net = CausalTAE(width=16).eval()
    x = torch.randn(1, 32, 223)
    x2 = x.clone()
    x2[:, 20:] = torch.randn(1, 12, 223)
    with torch.no_grad():
        assert torch.allclose(net.encode(x)[:, :5], net.encode(x2)[:, :5])
        assert not torch.allclose(net.encode(x)[:, 5:], net.encode(x2)[:, 5:])
    with pytest.raises(ValueError, match="multiple of 4"):
        net.encode(torch.randn(1, 30, 223))


def test_tiny_training_run_lowers_the_loss_and_writes_a_loadable_checkpoint(tmp_path):
    res = train_tae(tmp_path / "t.safetensors", steps=40, batch_size=8, window=32, width=32, lr=3e-3,
                    progress=False, test_clips=3)
    h = res["history"]
    assert h[-1]["feat"] < h[0]["feat"]
    t = load_tae(res["path"])
    assert t.config["train"]["steps"] == 40 and np.isfinite(res["test"]["mpjpe_m"])
    with pytest.raises(ValueError, match="multiple of 4"):
        train_tae(tmp_path / "u.safetensors", steps=1, window=30, progress=False)


def test_decoder_fine_tune_keeps_the_encoder(tmp_path):
    from physmodpo_plugins.generators._tae import finetune_decoder

    res = finetune_decoder(default_tae_path(), tmp_path / "s.safetensors", steps=2, batch_size=2, window=16,
                           progress=False, test_clips=1)
    a, b = load_tae(), load_tae(res["path"])
    f = canonical_features(load_default("test")[0])[:32]
    assert torch.equal(a.latents_from_features([f])[0], b.latents_from_features([f])[0])
    assert b.config["decoder_finetune"]["steps"] == 2
