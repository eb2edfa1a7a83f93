"""Masked tracking (``mujoco-hover``, the HOVER role): the tracker follows only a condition's
controlled targets and keeps its balance otherwise."""

import numpy as np
import pytest

from physmodpo_core import get_registry
from physmodpo_core.control import control_error, make_conditions
from physmodpo_core.data.dataset import load_default
from physmodpo_core.skeleton import SMPL_JOINTS
from physmodpo_core.types import Condition


@pytest.fixture(scope="module")
def smpl():
    return get_registry().create("embodiment", "smpl", {})


@pytest.fixture(scope="module")
def clip():
    return load_default("test")[0].slice(0, 60)  # a bow: the wrists move by up to 1 m/s


def _episode(emb, motion, condition, **params):
    from physmodpo_plugins.trackers.mujoco_wbc import WBCParams, _Episode, prepare_model

    p = WBCParams(masked=True, **params)
    return _Episode(emb, prepare_model(emb, p)[0], motion, condition, p)


def test_targets_move_between_their_controlled_frames(smpl, clip):
    """Between controlled frames at most ``TARGET_BRIDGE_S`` apart the target runs along the line
    between them at its speed; elsewhere the nearest one within 3 frames holds still."""
    from physmodpo_plugins.trackers.mujoco_wbc import TARGET_BRIDGE_S

    j = SMPL_JOINTS.index("left_wrist")
    mask = np.zeros((clip.n_frames, len(SMPL_JOINTS)), bool)
    far = 20 + int(TARGET_BRIDGE_S * clip.fps) + 2
    mask[[10, 14, 20, far], j] = True
    ep = _episode(smpl, clip, Condition("wave", clip.n_frames, clip.fps, clip.positions, mask))
    tgt, fps = clip.positions[:, j], clip.fps
    (_, pos, vel, acc, _, freq), = ep.target_tasks(12 / fps)
    assert np.allclose(pos, (tgt[10] + tgt[14]) / 2) and np.allclose(vel, (tgt[14] - tgt[10]) * fps / 4)
    assert not acc.any() and freq == ep.p.target_freq
    (_, pos, vel, _, _, _), = ep.target_tasks(14 / fps)
    assert np.allclose(pos, tgt[14])
    (_, pos, vel, _, _, _), = ep.target_tasks(22 / fps)  # past the bridge: the nearest, held still
    assert np.allclose(pos, tgt[20]) and not vel.any()
    assert ep.target_tasks((20 + far) / 2 / fps) == []  # more than 3 frames from any


@pytest.mark.parametrize("tracker", ["mujoco-hover", "pybullet-hover"])
def test_the_masked_tracker_follows_a_moving_wrist(smpl, clip, tracker):
    """Given only the pelvis and the left wrist on half of a bow's first 2 s, it keeps them to 2.6 cm
    on average (PyBullet 2.3), and its own feedback gain (``target_freq``) sets how closely: 5.9 cm
    at 4 rad/s (5.6).
    (Held still between controlled frames, and at the feet's gain whatever ``target_freq`` said,
    they were 6.4 cm off.)"""
    cond = make_conditions([clip], density=0.5, joints=("pelvis", "left_wrist"), max_frames=clip.n_frames)[0]
    reg = get_registry()
    errors = {}
    for freq in (15.0, 4.0):
        r = reg.create("tracker", tracker, {"target_freq": freq}).track(clip, smpl, condition=cond)
        assert r.success
        errors[freq] = control_error(r.motion, cond)
    assert errors[15.0] < 0.035 and errors[4.0] > 1.5 * errors[15.0], errors
