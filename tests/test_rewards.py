"""The built-in rewards: hand-computed values, the failure path, clipping, registration."""

from __future__ import annotations

import numpy as np
import pytest

from physmodpo_core.params import SpecError, validate_params
from physmodpo_core.registry import get_registry
from physmodpo_core.skeleton import smpl_skeleton
from physmodpo_core.testing.samples import conditions_for, failed_result, real_motions
from physmodpo_core.types import Condition, Motion, TrackResult
from physmodpo_plugins.rewards import ControlParams, SlideParams, TrackParams
from physmodpo_plugins.rewards.control import ControlReward
from physmodpo_plugins.rewards.m2t import M2TReward
from physmodpo_plugins.rewards.slide import SlideReward
from physmodpo_plugins.rewards.track import TrackReward

FPS = 30.0


def _ok(reference: Motion, tracked: Motion) -> TrackResult:
    return TrackResult(reference=reference, motion=tracked, success=True)


def _shifted(m: Motion, offset) -> Motion:
    return m.replace(root_pos=m.root_pos + np.asarray(offset, dtype=float))


def _rest_motion(n: int, root_xy_speed: float = 0.0, lift: float = 0.0, toe_z: float = 0.03) -> Motion:
    """The SMPL rest pose, toes ``toe_z`` above the floor (+ ``lift``), gliding along x at a speed."""
    skel = smpl_skeleton()
    rest = skel.rest_positions()
    toe = min(rest[skel.index("left_foot"), 2], rest[skel.index("right_foot"), 2]) - rest[0, 2]
    root = np.zeros((n, 3))
    root[:, 0] = np.arange(n) / FPS * root_xy_speed
    root[:, 2] = toe_z - toe + lift
    rot = np.zeros((n, skel.n_joints, 4))
    rot[..., 0] = 1.0
    return Motion(skel, FPS, root, rot, name="rest")


# ---------------------------------------------------------------------------- registration

def test_all_four_are_registered_with_params():
    reg = get_registry()
    for name in ("track", "slide", "m2t", "control"):
        info = reg.get("reward", name)
        assert info.params is not None and isinstance(info.factory, str) and ":" in info.factory
    r = reg.create("reward", "slide", {"h0": 0.04, "v0": 1, "feet": ["left_foot"]})
    assert r.params.v0 == 1.0 and r.params.feet == ("left_foot",) and r.name == "slide"


def test_bad_params_are_one_line_errors():
    with pytest.raises(SpecError, match="h1"):
        validate_params(SlideParams, {"h1": 0.05}, plugin="slide")
    with pytest.raises(SpecError, match="worst"):
        validate_params(TrackParams, {"worst": 1.0}, plugin="track")
    with pytest.raises(SpecError, match="h0"):
        validate_params(SlideParams, {"h0": -1.0}, plugin="slide")


# ---------------------------------------------------------------------------- track

def test_track_is_minus_mean_squared_joint_distance():
    m = real_motions()[0]
    r = TrackReward(TrackParams())
    s = r.score([_ok(m, m), _ok(m, _shifted(m, [0.1, 0.0, 0.0])), _ok(m, _shifted(m, [0.0, 0.3, 0.4]))],
                conditions_for([m, m, m]))
    # a root translation moves every joint by the same vector: the mean squared distance is its square
    assert np.allclose(s, [0.0, -0.01, -0.25], atol=1e-12)


def test_track_clips_to_worst_and_failures_get_exactly_worst():
    m = real_motions()[0]
    r = TrackReward(TrackParams(worst=-0.5))
    s = r.score([_ok(m, _shifted(m, [2.0, 0.0, 0.0])), failed_result(m)], conditions_for([m, m]))
    assert s[0] == -0.5 and s[1] == -0.5


def test_a_successful_result_with_a_shorter_motion_is_refused():
    m = real_motions()[0]
    bad = TrackResult(reference=m, motion=m.slice(0, 20), success=True)
    with pytest.raises(ValueError, match="failed result"):
        TrackReward().score([bad], conditions_for([m]))


def test_results_and_conditions_must_pair_up():
    m = real_motions()[0]
    with pytest.raises(ValueError, match="conditions"):
        TrackReward().score([_ok(m, m)], [])


# ---------------------------------------------------------------------------- slide

def test_slide_counts_low_fast_frame_pairs():
    n = 31
    r = SlideReward(SlideParams())
    cond = [Condition(text="x", n_frames=n)]

    def score(m):
        return float(r.score([_ok(m, m)], cond)[0])

    assert score(_rest_motion(n)) == 0.0  # standing still
    assert score(_rest_motion(n, root_xy_speed=1.0)) == -1.0  # toes at 3 cm gliding at 1 m/s: every pair
    assert score(_rest_motion(n, root_xy_speed=0.3)) == 0.0  # slower than v0
    assert score(_rest_motion(n, root_xy_speed=1.0, lift=0.05)) == 0.0  # toes at 8 cm: swinging, not sliding
    # glide for the first 10 frame pairs, then stand: 10 of 30 pairs slide
    m = _rest_motion(n)
    root = m.root_pos.copy()
    root[:11, 0] = np.arange(11) / FPS
    root[11:, 0] = root[10, 0]
    assert abs(score(m.replace(root_pos=root)) + 10 / 30) < 1e-12


def test_slide_thresholds_are_params():
    n = 31
    m = _rest_motion(n, root_xy_speed=1.0)
    cond = [Condition(text="x", n_frames=n)]
    assert SlideReward(SlideParams(v0=1.5)).score([_ok(m, m)], cond)[0] == 0.0
    assert SlideReward(SlideParams(h0=0.02)).score([_ok(m, m)], cond)[0] == 0.0
    assert SlideReward(SlideParams()).score([failed_result(m)], cond)[0] == -1.0


# ---------------------------------------------------------------------------- control

def test_control_is_minus_masked_mean_squared_error():
    m = real_motions()[0]
    p = m.positions
    mask = np.zeros(p.shape[:2], bool)
    targets = np.zeros_like(p)
    # pelvis at frames 0..9 off by 0.1 m, left wrist at frames 20..29 off by 0.3 m
    mask[:10, 0] = True
    targets[:10, 0] = p[:10, 0] + [0.1, 0.0, 0.0]
    w = smpl_skeleton().index("left_wrist")
    mask[20:30, w] = True
    targets[20:30, w] = p[20:30, w] + [0.0, 0.0, -0.3]
    cond = Condition(text="x", n_frames=m.n_frames, targets=targets, mask=mask)
    plain = Condition(text="x", n_frames=m.n_frames)
    s = ControlReward(ControlParams()).score([_ok(m, m), _ok(m, m), failed_result(m)], [cond, plain, cond])
    assert np.allclose(s[0], -(10 * 0.01 + 10 * 0.09) / 20, atol=1e-12)
    assert s[1] == 0.0  # no control: 0
    assert s[2] == -1.0


# ---------------------------------------------------------------------------- m2t

class _TableEvaluator:
    """A fixed, real lookup encoder: motion name -> vector, caption -> vector (unit)."""

    def __init__(self, motions: dict[str, np.ndarray], texts: dict[str, np.ndarray]) -> None:
        self.m = {k: v / np.linalg.norm(v) for k, v in motions.items()}
        self.t = {k: v / np.linalg.norm(v) for k, v in texts.items()}

    def encode_motions(self, motions):
        return np.stack([self.m[x.name] for x in motions]).astype(np.float32)

    def encode_texts(self, texts):
        return np.stack([self.t[x] for x in texts]).astype(np.float32)


def test_m2t_is_the_cosine_of_the_evaluator_embeddings():
    a, b = real_motions()[:2]
    ev = _TableEvaluator({a.name: np.array([1.0, 0.0, 0.0]), b.name: np.array([1.0, 1.0, 0.0])},
                         {"walk": np.array([1.0, 0.0, 0.0]), "bow": np.array([0.0, 0.0, 1.0])})
    r = M2TReward(evaluator=ev)
    conds = [Condition("walk", a.n_frames), Condition("walk", b.n_frames), Condition("bow", a.n_frames),
             Condition("walk", a.n_frames)]
    s = r.score([_ok(a, a), _ok(b, b), _ok(a, a), failed_result(a)], conds)
    assert np.allclose(s, [1.0, np.sqrt(0.5), 0.0, -1.0], atol=1e-6)


def _real_reward_evaluator():
    try:
        from physmodpo_core.evaluator import default_checkpoint, load_evaluator
    except ImportError:
        return None
    if not default_checkpoint("reward").exists():
        return None
    return load_evaluator("reward")


def test_m2t_with_the_trained_reward_evaluator():
    ev = _real_reward_evaluator()
    if ev is None:
        pytest.skip("the reward evaluator checkpoint is not trained yet (data/models/)")
    motions = list(real_motions())
    conds = conditions_for(motions)
    r = get_registry().create("reward", "m2t", {})
    s = r.score([_ok(m, m) for m in motions], conds)
    assert s.shape == (3,) and np.all(s >= -1) and np.all(s <= 1)
    # the matching caption scores above the average of the mismatched ones
    rolled = conds[1:] + conds[:1]
    mismatched = r.score([_ok(m, m) for m in motions], rolled)
    assert s.mean() > mismatched.mean()
