"""The trackers' support shift: root and centre-of-mass targets moved so that the reference's
zero-moment point stays over the sole corners it has down (physmodpo_core.support)."""

from __future__ import annotations

import numpy as np
import pytest

from physmodpo_core.feet import clamp_to_polygon
from physmodpo_core.support import ZMP_EDGE_FRAMES, near_flight, supported_shift, zero_moment_point
from physmodpo_plugins.trackers.mujoco_wbc import WBCParams, _Episode, prepare_model


@pytest.fixture(scope="module")
def walk(embedded_clip):
    return embedded_clip("dataset-1_walk_sad_002", 90)


@pytest.fixture(scope="module")
def model(smpl):
    return prepare_model(smpl, WBCParams())[0]


def _misses(ep, com) -> np.ndarray:
    """Per supported frame (away from the ends and from flight): how far the path's zero-moment point
    is outside the hull of the reference's sole corners that are down, m."""
    zmp = zero_moment_point(com, ep.motion.fps)
    near = near_flight(ep.ref_contact, ep.motion.fps)
    out = []
    for t in range(ZMP_EDGE_FRAMES, len(com) - ZMP_EDGE_FRAMES):
        pts = [(ep.target.positions[t, j] + ep.ctrl.sole[k] @ ep.target.world_rotations[t, j].T)[ep.sole_down[t, k], :2]
               for k, j in enumerate(ep.foot_joint)]
        pts = np.vstack(pts)
        if not near[t] and len(pts):
            out.append(np.linalg.norm(clamp_to_polygon(zmp[t], pts, 0.0) - zmp[t]))
    return np.array(out)


def test_a_negative_margin_is_refused():
    with pytest.raises(ValueError, match="support_margin"):
        WBCParams(support_margin=-0.01)


def test_a_static_lean_past_the_toes_is_taken_back_over_the_foot():
    """A path standing 10 cm ahead of a 20 x 10 cm foot: the shift takes its zero-moment point
    back inside the foot (shrunk by the margin) on every frame the solve holds, with a constant
    shift: a standing path has no acceleration to spend."""
    T, fps = 60, 30.0
    com = np.tile([0.30, 0.0, 0.9], (T, 1))
    foot = np.array([[0.0, -0.05], [0.2, -0.05], [0.2, 0.05], [0.0, 0.05]])
    d = supported_shift(com, fps, np.ones((T, 1), bool), lambda t: foot, 0.02)
    mid = slice(ZMP_EDGE_FRAMES, T - ZMP_EDGE_FRAMES)
    want = clamp_to_polygon(com[0, :2], foot, 0.02) - com[0, :2]
    assert -0.13 < want[0] < -0.1 and want[1] == pytest.approx(0.0)
    np.testing.assert_allclose(d[mid], np.tile(want, (T - 2 * ZMP_EDGE_FRAMES, 1)), atol=1e-3)
    np.testing.assert_allclose(d, np.tile(d[T // 2], (T, 1)), atol=1e-3)  # the free ends too
    # a path already over its foot, or with no foot down, is left where it is
    assert np.abs(supported_shift(com - [0.2, 0, 0], fps, np.ones((T, 1), bool), lambda t: foot, 0.02)).max() < 1e-6
    assert np.abs(supported_shift(com, fps, np.zeros((T, 1), bool), lambda t: None, 0.02)).max() < 1e-12


def test_the_shift_puts_a_walks_zero_moment_point_over_its_planted_soles(smpl, model, walk):
    ep = _Episode(smpl, model, walk, None, WBCParams(support_shift=True))
    com, _ = ep._reference_centroidal()  # the shifted reference's
    before = _misses(ep, com - np.c_[ep.support_d, np.zeros(len(com))])
    after = _misses(ep, com)
    assert before.mean() > 0.005  # the capture's own point leaves its feet, by several mm on average
    assert after.mean() < 0.5 * before.mean(), (before.mean(), after.mean())
    assert np.mean(after > 0.01) < 0.5 * np.mean(before > 0.01)
    assert 0.005 < np.abs(ep.support_d).max() < 0.05  # cm, not decimetres, on a plain walk


def test_only_the_root_and_centre_of_mass_targets_move(smpl, model, walk):
    """The shift moves the root's horizontal target (position, velocity and acceleration, consistently)
    and the centre-of-mass target; the joints, the swing feet's targets, the contact schedule and
    what the errors are measured against stay the reference's."""
    off = _Episode(smpl, model, walk, None, WBCParams(support_shift=False))
    on = _Episode(smpl, model, walk, None, WBCParams(support_shift=True))
    d = on.support_d
    assert np.array_equal(off.support_d, np.zeros_like(d)) and np.abs(d).max() > 1e-3
    np.testing.assert_allclose(on.ref.qpos[:, :2] - off.ref.qpos[:, :2], d, atol=1e-12)
    np.testing.assert_array_equal(on.ref.qpos[:, 2:], off.ref.qpos[:, 2:])
    np.testing.assert_array_equal(on.ref.qvel[:, 2:], off.ref.qvel[:, 2:])
    fps = walk.fps
    np.testing.assert_allclose(on.ref.qvel[:, :2] - off.ref.qvel[:, :2], np.gradient(d, axis=0) * fps, atol=1e-9)
    np.testing.assert_allclose(on.ref.qacc[:, :2] - off.ref.qacc[:, :2],
                               np.gradient(np.gradient(d, axis=0), axis=0) * fps ** 2, atol=1e-7)
    com_off, com_on = off._reference_centroidal(), on._reference_centroidal()
    np.testing.assert_allclose(com_on[0][:, :2] - com_off[0][:, :2], d, atol=1e-9)  # the whole body moved
    np.testing.assert_allclose(on.com_ref.pos[5:-5, :2] - off.com_ref.pos[5:-5, :2], d[5:-5], atol=3e-3)
    for a, b in zip(on.foot_ref, off.foot_ref):
        np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(on.ref_contact, off.ref_contact)
    assert on.motion is walk and off.motion is walk


def test_the_feasibility_residual_measures_the_reference_not_the_shifted_targets(smpl, walk):
    """``reference_wrench_residual`` asks how feasible the reference is; the support shift is the
    tracker's answer to it, so it is left out there (a rigid shift of the whole body, feet and all,
    would only add its own acceleration)."""
    from physmodpo_plugins.trackers.mujoco_wbc import reference_wrench_residual

    clip = walk.slice(0, 30)
    a = reference_wrench_residual(smpl, clip, WBCParams(support_shift=True))
    b = reference_wrench_residual(smpl, clip, WBCParams(support_shift=False))
    np.testing.assert_array_equal(a, b)


def test_a_walk_the_reactive_tracker_lost_is_held_with_the_shift(smpl, embedded_clip):
    """walk_angry_001's capture has its zero-moment point up to 30 cm off its planted soles on single
    frames of its first 3 s; followed as captured, the reactive tracker loses it at frame 72."""
    from physmodpo_core import get_registry

    clip = embedded_clip("dataset-1_walk_angry_001", 80)
    reg = get_registry()
    off = reg.create("tracker", "mujoco-wbc", {"support_shift": False}).track(clip, smpl)
    on = reg.create("tracker", "mujoco-wbc", {"support_shift": True}).track(clip, smpl)
    assert not off.success and off.failure_frame < 79
    assert on.success, on.failure_reason
    # the result says how far the targets were moved
    assert off.info["support_shift_max"] == 0.0 == off.info["support_shift_mean"]
    assert 0.0 < on.info["support_shift_mean"] < on.info["support_shift_max"] < 0.1
