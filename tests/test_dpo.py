"""Diffusion-DPO: the loss numerically, and the trainer on a tiny untrained omnicontrol generator."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from physmodpo_core.dpo import DPOTrainer, dpo_loss, implicit_accuracy, lr_at, train_dpo
from physmodpo_core.spec import TrainingSettings
from physmodpo_core.testing.samples import conditions_for, real_motions
from physmodpo_core.types import PreferencePair, RewardScores

LOG2 = math.log(2.0)


# ---------------------------------------------------------------------------- the loss

def _t(x, grad=False):
    return torch.tensor(x, dtype=torch.float64, requires_grad=grad)


def test_loss_is_log2_when_model_equals_reference():
    e_w, e_l = _t([0.3, 0.7, 1.1]), _t([0.5, 0.2, 1.4])
    loss, st = dpo_loss(e_w, e_l, e_w.clone(), e_l.clone(), beta=20.0)
    assert abs(float(loss) - LOG2) < 1e-12
    assert st["z"] == 0.0 and st["margin"] == 0.0 and st["acc"] == 0.0  # acc counts z < 0 strictly


def test_gradients_push_winner_error_down_and_loser_error_up():
    e_w, e_l = _t([0.4, 0.6], grad=True), _t([0.5, 0.5], grad=True)
    beta = 10.0
    loss, _ = dpo_loss(e_w, e_l, e_w.detach(), e_l.detach(), beta)
    loss.backward()
    # dL/de_w = beta/2 * sigmoid(beta/2 * z) / B = beta/4/B at z = 0; dL/de_l the opposite
    assert np.allclose(e_w.grad.numpy(), beta / 4 / 2) and np.allclose(e_l.grad.numpy(), -beta / 4 / 2)
    # gradient descent on the loss lowers e_w - e_l relative to the reference
    with torch.no_grad():
        z_after = (e_w - 0.01 * e_w.grad) - (e_l - 0.01 * e_l.grad) - (e_w - e_l)
    assert torch.all(z_after < 0)


def test_reference_errors_get_no_gradient():
    e_w, e_l = _t([0.4], grad=True), _t([0.5], grad=True)
    r_w, r_l = _t([0.3], grad=True), _t([0.6], grad=True)
    loss, _ = dpo_loss(e_w, e_l, r_w, r_l, 5.0)
    loss.backward()
    assert r_w.grad is None and r_l.grad is None and e_w.grad is not None


def test_batch_mean_is_taken_after_the_log_sigmoid():
    z = np.array([-2.0, 2.0])
    zeros = _t([0.0, 0.0])
    loss, st = dpo_loss(_t(z), zeros, zeros, zeros, beta=1.0)
    expected = np.mean(np.log1p(np.exp(0.5 * z)))  # -log sigmoid(-z/2) = softplus(z/2)
    assert abs(float(loss) - expected) < 1e-12
    assert abs(float(loss) - LOG2) > 0.05  # averaging z first would give log 2
    assert st["acc"] == 0.5 and st["z"] == 0.0


def test_beta_scales_z():
    zeros = _t([0.0, 0.0, 0.0])
    z = _t([0.1, -0.3, 0.05])
    a, _ = dpo_loss(z, zeros, zeros, zeros, beta=20.0)
    b, _ = dpo_loss(2 * z, zeros, zeros, zeros, beta=10.0)
    c, st = dpo_loss(z, zeros, zeros, zeros, beta=5.0)
    assert abs(float(a) - float(b)) < 1e-12 and float(c) != float(a)
    assert abs(st["margin"] - float((-2.5 * z).mean())) < 1e-12 and abs(st["acc"] - 1 / 3) < 1e-12


def test_loss_rejects_bad_inputs():
    x = _t([0.1, 0.2])
    with pytest.raises(ValueError, match="beta"):
        dpo_loss(x, x, x, x, beta=0.0)
    with pytest.raises(ValueError, match="shape"):
        dpo_loss(x, _t([0.1]), x, x, beta=1.0)


def test_warmup_is_linear_then_constant():
    assert [lr_at(s, 1.0, 4) for s in range(6)] == [0.25, 0.5, 0.75, 1.0, 1.0, 1.0]
    assert lr_at(0, 2e-3, 0) == 2e-3


# ---------------------------------------------------------------------------- the trainer

@pytest.fixture(scope="module")
def gen():
    """A tiny untrained omnicontrol (a real x0-predicting diffusion model) and its initial weights."""
    from physmodpo_core.registry import get_registry

    torch.set_num_threads(1)
    g = get_registry().create("generator", "omnicontrol", {
        "checkpoint": "none", "width": 32, "layers": 1, "heads": 2, "ff": 64, "control_width": 16,
        "control_ff": 32, "dropout": 0.0, "diffusion_steps": 100, "seed": 0})
    init = {k: v.clone() for k, v in g.model.state_dict().items()}
    return g, init


@pytest.fixture(scope="module")
def pairs():
    """Winners: real clips; losers: the same clips with a jittering root (same condition and length)."""
    motions = list(real_motions(3, 30))
    conds = conditions_for(motions)
    rng = np.random.default_rng(0)
    out = []
    for m, c in zip(motions, conds):
        jitter = m.replace(root_pos=m.root_pos + rng.normal(0, 0.05, m.root_pos.shape), name=m.name + "-jitter")
        out.append(PreferencePair(c, m, jitter, RewardScores({"track": 0.0}), RewardScores({"track": -0.1}), gap=1.0))
    return out


def _reset(gen):
    g, init = gen
    g.model.load_state_dict(init)
    g.reference_model = None
    return g


def _settings(**kw):
    base = dict(steps=30, batch_size=3, lr=3e-3, warmup_steps=3, beta=20.0, lambda_sft=1.0, grad_clip=1.0,
                train_params="all")
    base.update(kw)
    return TrainingSettings(**base)


def _flat(model):
    return torch.cat([p.detach().flatten() for p in model.parameters()])


def test_training_raises_implicit_accuracy_above_half(gen, pairs):
    g = _reset(gen)
    hist = train_dpo(g, pairs, _settings(), seed=0, progress=False)
    assert len(hist) == 30
    assert set(hist[0]) >= {"loss", "dpo", "sft", "acc", "margin", "lr", "grad_norm"}
    assert abs(hist[0]["dpo"] - LOG2) < 1e-5  # the first step sees model == reference
    ev = implicit_accuracy(g, pairs, beta=20.0, seed=123, draws=8)
    print("implicit accuracy after 30 steps:", ev)
    assert ev["acc"] > 0.5 and ev["loss"] < LOG2 and ev["margin"] > 0, ev
    assert g.model.training is False  # set_training(False) after


def test_reference_does_not_move_while_the_model_does(gen, pairs):
    g = _reset(gen)
    init = _flat(g.model).clone()
    train_dpo(g, pairs, _settings(steps=10), seed=1, progress=False)
    assert torch.equal(_flat(g.reference_model), init)  # the snapshot taken at the start, untouched
    assert not torch.equal(_flat(g.model), init)
    assert all(not p.requires_grad for p in g.reference_model.parameters())


def test_keep_and_refresh_reference_policies(gen, pairs):
    g = _reset(gen)
    keep = DPOTrainer(g, _settings(steps=15), reference="keep")
    keep.train(pairs, seed=0, progress=False)
    ref1 = _flat(g.reference_model).clone()
    h2 = keep.train(pairs, seed=1, progress=False)
    assert torch.equal(_flat(g.reference_model), ref1) and abs(h2[0]["dpo"] - LOG2) > 1e-4
    g = _reset(gen)
    fresh = DPOTrainer(g, _settings(steps=15), reference="refresh")
    fresh.train(pairs, seed=0, progress=False)
    h2 = fresh.train(pairs, seed=1, progress=False)
    assert abs(h2[0]["dpo"] - LOG2) < 1e-5 and fresh.rounds == 2
    with pytest.raises(ValueError, match="reference"):
        DPOTrainer(g, _settings(), reference="sometimes")


def test_same_seed_same_history_and_weights(gen, pairs):
    g = _reset(gen)
    h1 = train_dpo(g, pairs, _settings(steps=8), seed=7, progress=False)
    w1 = _flat(g.model).clone()
    g = _reset(gen)
    h2 = train_dpo(g, pairs, _settings(steps=8), seed=7, progress=False)
    assert h1 == h2 and torch.equal(w1, _flat(g.model))
    g = _reset(gen)
    h3 = train_dpo(g, pairs, _settings(steps=8), seed=8, progress=False)
    assert [h["loss"] for h in h3] != [h["loss"] for h in h1]


def test_dropout_is_seeded_and_the_callers_rng_is_left_alone(gen, pairs):
    from physmodpo_core.registry import get_registry

    g0, _ = gen
    g = get_registry().create("generator", "omnicontrol", {
        "checkpoint": "none", "width": 32, "layers": 1, "heads": 2, "ff": 64, "control_width": 16,
        "control_ff": 32, "dropout": 0.3, "diffusion_steps": 100, "seed": 0})
    g.set_statistics(g0.normalizer, g0.hint_mean, g0.hint_std)
    init = {k: v.clone() for k, v in g.model.state_dict().items()}
    torch.manual_seed(1234)
    state = torch.random.get_rng_state()
    h1 = train_dpo(g, pairs, _settings(steps=5), seed=5, progress=False)
    assert torch.equal(torch.random.get_rng_state(), state)
    g.model.load_state_dict(init)
    torch.manual_seed(999)  # a different caller state does not change the run
    h2 = train_dpo(g, pairs, _settings(steps=5), seed=5, progress=False)
    assert h1 == h2
    assert abs(h1[0]["dpo"] - LOG2) > 1e-6  # dropout in training mode: the model differs from the reference


def test_dpo_weight_zero_trains_through_sft_only(gen, pairs):
    # with the DPO weight at 0 the losers cannot matter: other losers give the very same weights
    other = [replace(p, loser=pairs[(i + 1) % len(pairs)].winner) for i, p in enumerate(pairs)]
    s = _settings(steps=8, dpo_weight=0.0)
    g = _reset(gen)
    h1 = train_dpo(g, pairs, s, seed=3, progress=False)
    w1 = _flat(g.model).clone()
    g = _reset(gen)
    train_dpo(g, other, s, seed=3, progress=False)
    assert torch.equal(w1, _flat(g.model))
    assert not torch.equal(w1, _flat(_reset(gen).model))  # but SFT did move them
    assert all(abs(h["loss"] - h["sft"]) < 1e-6 for h in h1)  # lambda_sft = 1: the loss is the SFT term
    # and with the DPO term on, the losers do matter
    g = _reset(gen)
    train_dpo(g, pairs, _settings(steps=8), seed=3, progress=False)
    wa = _flat(g.model).clone()
    g = _reset(gen)
    train_dpo(g, other, _settings(steps=8), seed=3, progress=False)
    assert not torch.equal(wa, _flat(g.model))


def test_history_records_lr_schedule_and_clipped_grad_norm(gen, pairs):
    g = _reset(gen)
    logged = []
    h = train_dpo(g, pairs, _settings(steps=5, warmup_steps=4, lr=1e-3), seed=0, progress=False, log=logged.append)
    assert logged == h
    assert [r["lr"] for r in h] == pytest.approx([2.5e-4, 5e-4, 7.5e-4, 1e-3, 1e-3])
    assert all(np.isfinite(r["grad_norm"]) and r["grad_norm"] > 0 for r in h)


def test_no_pairs_and_zero_steps(gen, pairs):
    g = _reset(gen)
    with pytest.raises(ValueError, match="no preference pairs"):
        train_dpo(g, [], _settings(), seed=0, progress=False)
    assert train_dpo(g, [], _settings(steps=0), seed=0, progress=False) == []
    with pytest.raises(ValueError, match="parameter group"):
        train_dpo(g, pairs, _settings(train_params="wings"), seed=0, progress=False)
    with pytest.raises(ValueError, match="nothing to train"):
        train_dpo(g, pairs, _settings(dpo_weight=0.0, lambda_sft=0.0), seed=0, progress=False)


def test_max_epochs_caps_the_steps_of_a_round():
    from physmodpo_core.dpo import n_steps
    from physmodpo_core.spec import TrainingSettings

    s = TrainingSettings(steps=300, batch_size=16, max_epochs=20.0)
    assert n_steps(s, 13) == 17  # ceil(20 * 13 / 16)
    assert n_steps(s, 1000) == 300  # many pairs: the step count rules
    assert n_steps(TrainingSettings(steps=300, batch_size=16), 13) == 300  # no cap by default
    assert n_steps(TrainingSettings(steps=300, batch_size=16, max_epochs=0.01), 3) == 1
    import pytest

    with pytest.raises(ValueError, match="max_epochs"):
        TrainingSettings(max_epochs=-1.0)


def test_a_capped_round_keeps_its_warmup_share():
    from physmodpo_core.dpo import n_steps, n_warmup
    from physmodpo_core.spec import TrainingSettings

    s = TrainingSettings(steps=300, batch_size=16, max_epochs=25.0, warmup_steps=30)
    assert n_steps(s, 13) == 21 and n_warmup(s, 13) == 3  # ceil(30 * 21 / 300): the round reaches its lr
    assert n_warmup(s, 1000) == 30  # uncapped: as given
    assert n_warmup(TrainingSettings(steps=60, warmup_steps=10), 5) == 10


def test_a_round_runs_the_capped_number_of_steps(gen, pairs):
    g = _reset(gen)
    hist = train_dpo(g, pairs, _settings(steps=30, batch_size=3, max_epochs=4.0), seed=0, progress=False)
    assert len(hist) == 4  # ceil(4 epochs * 3 pairs / batch 3), not 30
