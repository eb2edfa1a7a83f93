"""The two text-motion evaluators: shipped checkpoints, invariances, metrics, errors, training."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from physmodpo_core.data.dataset import load_default
from physmodpo_core.evaluator import (ROLES, canonicalize, clear_cache, default_checkpoint, load_evaluator,
                                      m2t_score, retrieval_metrics, train_evaluator)
from physmodpo_core.representation import encode
from physmodpo_core.rotations import axis_angle_to_quat, quat_mul, quat_rotate


@pytest.fixture(scope="module")
def test_clips():
    return load_default("test")


def _move(motion, dxy=(3.0, -2.0), yaw=1.1):
    """The motion rotated about the world vertical through the origin, then shifted on the floor."""
    q = axis_angle_to_quat(np.array([0.0, 0.0, yaw]))
    root = quat_rotate(np.broadcast_to(q, (motion.n_frames, 4)), motion.root_pos)
    root = root + np.array([dxy[0], dxy[1], 0.0])
    rot = np.array(motion.rotations)
    rot[:, 0] = quat_mul(np.broadcast_to(q, (motion.n_frames, 4)), rot[:, 0])
    return motion.replace(root_pos=root, rotations=rot)


@pytest.mark.parametrize("role", ROLES)
def test_shipped_checkpoint_loads(role):
    ev = load_evaluator(role)
    assert ev.role == role
    assert ev.config["role"] == role
    assert load_evaluator(role) is ev  # cached per process
    assert "test" in ev.config["metrics"] and ev.config["train"]["seconds"] > 0


def test_reward_and_judge_are_different_models():
    r, j = load_evaluator("reward"), load_evaluator("judge")
    assert r.model_id != j.model_id
    assert r.config["arch"] != j.config["arch"]
    assert r.config["train"]["seed"] != j.config["train"]["seed"]


@pytest.mark.parametrize("role", ROLES)
def test_shapes_unit_norm_determinism(role, test_clips):
    ev = load_evaluator(role)
    clips = test_clips[:4]
    a = ev.encode_motions(clips)
    b = ev.encode_motions(clips)
    assert a.shape == (4, ev.dim) and a.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(a, b)
    single = np.concatenate([ev.encode_motions([m]) for m in clips])
    np.testing.assert_allclose(single, a, atol=1e-5)  # padding in a batch changes nothing
    t = ev.encode_texts(["a person walks forward", "someone waves the right hand"])
    assert t.shape == (2, ev.dim) and t.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-5)
    np.testing.assert_array_equal(t, ev.encode_texts(["a person walks forward", "someone waves the right hand"]))
    assert ev.encode_motions([]).shape == (0, ev.dim)
    assert ev.encode_texts([]).shape == (0, ev.dim)


def test_canonicalize_moves_start_to_origin_facing_x(test_clips):
    f = canonicalize(encode(_move(test_clips[0], yaw=2.5)))
    np.testing.assert_allclose(f[0, :2], 0.0, atol=1e-9)
    g = canonicalize(encode(test_clips[0]))
    np.testing.assert_allclose(f, g, atol=1e-4)
    rel = f[0, 147:219].reshape(24, 3)
    across = rel[1] - rel[2] + rel[16] - rel[17]
    assert abs(across[0]) < 1e-6 and across[1] > 0  # left side along +Y, so facing +X


@pytest.mark.parametrize("role", ROLES)
def test_invariant_to_floor_translation_and_heading(role, test_clips):
    ev = load_evaluator(role)
    clips = test_clips[:3]
    base = ev.encode_motions(clips)
    moved = ev.encode_motions([_move(m, (5.0, -3.0), 1.3) for m in clips])
    np.testing.assert_allclose(moved, base, atol=2e-4)
    # a change that is not a floor motion (lifting the body by 0.5 m) does change the code
    lifted = ev.encode_motions([m.replace(root_pos=m.root_pos + [0, 0, 0.5]) for m in clips])
    assert np.abs(lifted - base).max() > 1e-3


@pytest.mark.parametrize("role", ROLES)
@pytest.mark.parametrize("n", [1, 5])
def test_short_motions(role, n, test_clips):
    ev = load_evaluator(role)
    m = test_clips[1].slice(10, 10 + n)
    e = ev.encode_motions([m, test_clips[2]])
    assert e.shape == (2, ev.dim) and np.all(np.isfinite(e))
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)


@pytest.mark.parametrize("role", ROLES)
def test_own_caption_beats_other_content(role, test_clips):
    ev = load_evaluator(role)
    me = ev.encode_motions(test_clips)
    caps = [m.meta["captions"][0] for m in test_clips]
    te = ev.encode_texts(caps)
    content = np.array([m.meta["content"] for m in test_clips])
    cos = me @ te.T
    own = np.diag(cos)
    other = np.array([cos[i, content != content[i]].mean() for i in range(len(caps))])
    assert own.mean() > other.mean() + 0.1
    assert np.mean(own > other) > 0.8
    assert m2t_score(me, te) > m2t_score(me, te[np.roll(np.arange(len(caps)), 7)])


def test_retrieval_metrics_perfect_and_random():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(64, 16))
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    caps = [f"caption {i}" for i in range(64)]
    r = retrieval_metrics(e, e, caps)
    assert r["R@1"] == 1.0 and r["m2t_R@1"] == 1.0 and r["mm_dist"] == pytest.approx(0.0, abs=1e-9)
    assert r["batch_size"] == 32
    t = rng.normal(size=(64, 16))
    r = retrieval_metrics(e, t / np.linalg.norm(t, axis=1, keepdims=True), caps, rounds=50)
    assert 0.0 < r["R@1"] < 0.1 and r["R@1"] <= r["R@2"] <= r["R@3"]


def test_retrieval_batches_hold_distinct_captions():
    # two pairs share a caption: if they landed in one batch, the motion of the other one would
    # tie with the own motion and lower R@1 below 1; distinct batches keep it at 1
    e = np.eye(40)
    caps = [f"c{i}" for i in range(40)]
    caps[1] = caps[0]
    t = e.copy()
    t[1] = (e[0] + 0.6 * e[1]) / np.linalg.norm(e[0] + 0.6 * e[1])  # nearer motion 0 than its own
    r = retrieval_metrics(e, t, caps, rounds=30)
    assert r["R@1"] == 1.0
    caps[1] = "c1"  # now they may share a batch, and text 1 then retrieves motion 0
    assert retrieval_metrics(e, t, caps, rounds=30)["R@1"] < 1.0
    with pytest.raises(ValueError, match="must match"):
        retrieval_metrics(e, e[:3], caps)


def test_bad_role_and_missing_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="unknown evaluator role"):
        load_evaluator("critic")
    with pytest.raises(ValueError, match="no evaluator checkpoint"):
        load_evaluator("reward", tmp_path / "nothing.safetensors")


def test_corrupt_checkpoint_and_wrong_role(tmp_path):
    src = default_checkpoint("reward")
    dst = tmp_path / "evaluator-reward.safetensors"
    shutil.copy(src, dst)
    shutil.copy(src.with_suffix(".json"), dst.with_suffix(".json"))
    assert load_evaluator("reward", dst).role == "reward"
    with pytest.raises(ValueError, match="not 'judge'"):
        load_evaluator("judge", dst)
    data = dst.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="corrupt evaluator checkpoint") as e:
        load_evaluator("reward", dst)
    assert "\n" not in str(e.value)
    # damaged weights without the hash to catch it: safetensors itself refuses
    cfg = json.loads(dst.with_suffix(".json").read_text())
    cfg.pop("sha256")
    dst.with_suffix(".json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="corrupt evaluator checkpoint"):
        load_evaluator("reward", dst)
    dst.with_suffix(".json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt evaluator config"):
        load_evaluator("reward", dst)


def test_encode_rejects_non_motion():
    ev = load_evaluator("reward")
    with pytest.raises(ValueError, match="expected a Motion"):
        ev.encode_motions([np.zeros((10, 223))])
    with pytest.raises(ValueError, match="list of strings"):
        ev.encode_texts("a person walks")


@pytest.mark.parametrize("role", ROLES)
def test_tiny_training_run(role, tmp_path):
    res = train_evaluator(role, tmp_path, steps=40, seed=3, tiny=True, max_clips=32, batch_size=16,
                          crop=(20, 60), eval_every=1000, progress=False)
    assert res["loss_last"] < res["loss_first"]
    assert res["test"]["batch_size"] == 32 and 0.0 <= res["test"]["R@3"] <= 1.0
    path = tmp_path / f"evaluator-{role}.safetensors"
    assert res["path"] == str(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"evaluator-{role}.json", path.name]
    ev = load_evaluator(role, path)
    assert ev.config["train"]["steps"] == 40 and ev.dim == 32
    e = ev.encode_motions(load_default("val")[:2])
    np.testing.assert_allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    clear_cache()


def test_train_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown evaluator role"):
        train_evaluator("critic", tmp_path, steps=1)
    with pytest.raises(ValueError, match="steps must be"):
        train_evaluator("reward", tmp_path, steps=0)
    assert not any(tmp_path.iterdir())


def test_cli_bad_role_exit_code(tmp_path):
    from typer.testing import CliRunner

    from cli.main import app

    r = CliRunner().invoke(app, ["train", "evaluator", "--role", "critic", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "unknown role" in r.output
