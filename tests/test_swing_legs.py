"""Swinging legs in the whole-body tracker: their feet's Cartesian tasks lead, not their captured angles.

Captured swing feet often drag the toe through the floor. Followed with the same weight as every
other joint, those angles pressed the simulated toe into the floor until friction held the foot
back, and the step never landed: the reactive controller lost every walking clip within about a
second. ``swing_joint_weight`` weights the swinging legs' joints down and ``swing_lift`` lifts a
swinging foot that touches the floor; ``step_gain`` puts a swinging foot down where it catches a
drifting centre of mass.
"""

import numpy as np
import pytest

from physmodpo_core import get_registry
from physmodpo_plugins.trackers.mujoco_wbc import WBCParams

OLD = {"swing_joint_weight": 1.0, "swing_lift": 0.0, "foot_freq": 10.0}


@pytest.fixture(scope="module")
def walk(embedded_clip):
    return embedded_clip("dataset-1_walk_sad_002", 40)  # (walk-turn-right, normal, until the legs' contacts became soft)


def _track(params, motion, emb):
    return get_registry().create("tracker", "mujoco-wbc", params).track(motion, emb)


def test_bad_swing_params_are_refused():
    with pytest.raises(ValueError, match="swing_joint_weight"):
        WBCParams(swing_joint_weight=0.0)
    with pytest.raises(ValueError, match="swing_joint_weight"):
        WBCParams(swing_joint_weight=1.5)
    with pytest.raises(ValueError, match="swing_lift"):
        WBCParams(swing_lift=-0.01)


def test_a_walk_the_old_weighting_lost_is_held(smpl, walk):
    old = _track(OLD, walk, smpl)
    assert not old.success and old.failure_frame < 39
    new = _track({}, walk, smpl)
    assert new.success, new.failure_reason
    assert float(np.mean(new.diagnostics["body_pos_error"])) < 0.06


def test_only_the_swinging_legs_joints_are_weighted_down(smpl, walk):
    from physmodpo_plugins.trackers.mujoco_wbc import MujocoWBC, _Episode

    tr = MujocoWBC(WBCParams())
    model, _, _ = tr._model(smpl)
    ep = _Episode(smpl, model, walk, None, tr.params)
    left = [b for b in ep.ctrl.feet if model.body(b).name.startswith("left")]
    tasks = ep._point_tasks(left, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2))
    w = ep.swing_weights(tasks)
    base = ep.ctrl.w_diag
    low = np.flatnonzero(w != base)
    names = {model.joint(model.dof_jntid[d]).name.rsplit("_", 1)[0] for d in low}
    assert names == {"left_hip", "left_knee", "left_ankle", "left_foot"}
    np.testing.assert_allclose(w[low], tr.params.swing_joint_weight * base[low])
    assert ep.swing_weights(ep._no_tasks) is None
    assert _Episode(smpl, model, walk, None, WBCParams(swing_joint_weight=1.0)).swing_weights(tasks) is None


def test_a_swinging_foot_on_the_floor_is_lifted(smpl, walk):
    """A foot whose lowest sole corner touches the floor gets its target raised until that corner would
    be ``swing_lift`` up; a foot in the air keeps its target."""
    import mujoco

    from physmodpo_plugins.trackers.mujoco_wbc import MujocoWBC, _Episode

    tr = MujocoWBC(WBCParams())
    model, _, _ = tr._model(smpl)
    ep = _Episode(smpl, model, walk, None, tr.params)
    data = mujoco.MjData(model)
    k = 0
    b = ep.ctrl.feet[k]

    def lowest_corner():
        mujoco.mj_kinematics(model, data)
        return data.xpos[b, 2] + np.min(ep.ctrl.sole[k] @ data.xmat[b].reshape(3, 3)[2])

    data.qpos[:] = ep.ref.qpos[0]
    data.qpos[2] -= lowest_corner() - 0.002  # that foot's lowest corner 2 mm above the floor
    low = lowest_corner()
    assert low == pytest.approx(0.002)
    target = data.xpos[b].copy()
    target[2] -= 0.02
    lifted = ep._lifted(data, k, b, target)
    assert lifted[2] == pytest.approx(data.xpos[b, 2] + 0.03 - low)
    np.testing.assert_array_equal(lifted[:2], target[:2])
    data.qpos[2] += 0.2  # the whole body 20 cm up: the foot is in the air
    mujoco.mj_kinematics(model, data)
    target = data.xpos[b].copy()
    assert ep._lifted(data, k, b, target) is target


def test_capture_point_stepping_shifts_the_swing_feet_by_the_com_error(smpl, walk):
    """``step_gain`` (1 by default) moves the swing feet's targets by the centre of mass's position error
    plus its velocity error times the pendulum time constant, at most ``max_step_offset``; 0 is off."""
    import mujoco

    from physmodpo_plugins.trackers.mujoco_wbc import MujocoWBC, _Episode

    tr = MujocoWBC(WBCParams())
    model, _, _ = tr._model(smpl)
    ep = _Episode(smpl, model, walk, None, tr.params)
    data = mujoco.MjData(model)

    def offset(shift_xy, params=tr.params):
        e = ep if params is tr.params else _Episode(smpl, model, walk, None, params)
        data.qpos[:] = e.ref.qpos[10]
        data.qvel[:] = e.ref.qvel[10]
        data.qpos[:2] += shift_xy
        mujoco.mj_forward(model, data)
        return e.step_offset(data, 10 / walk.fps)

    base = offset(np.zeros(2))
    moved = offset(np.array([0.03, -0.02]))
    assert base[2] == moved[2] == 0.0
    np.testing.assert_allclose(moved[:2] - base[:2], [0.03, -0.02], atol=1e-9)  # gain 1, same velocity
    far = offset(np.array([1.0, 0.0]))
    assert np.linalg.norm(far[:2]) == pytest.approx(tr.params.max_step_offset)
    off = offset(np.array([0.03, -0.02]), WBCParams(step_gain=0.0))
    np.testing.assert_array_equal(off, np.zeros(3))


def test_a_run_s_landings_are_planted_but_not_a_walk_s_dragged_toes(smpl):
    """``flight_landing_height``: a foot at the floor that still moves (a landing or a push-off smeared
    over a frame or two at 30 fps) is planted only where the reference has no other foot planted. A
    run gains planted frames; a walk, whose dragged swing toes sit at the floor while the other foot
    stands, gains none."""
    from physmodpo_core.data.dataset import load_default
    from physmodpo_plugins.trackers.mujoco_wbc import MujocoWBC, _Episode

    clips = {m.name: m for m in load_default("test")}
    tr = MujocoWBC(WBCParams())
    model, _, _ = tr._model(smpl)
    off = WBCParams(flight_landing_height=0.0)
    run = clips["dataset-2_run_active_005"]
    walk = clips["dataset-1_walk_sad_002"]
    on_run, off_run = (_Episode(smpl, model, run, None, p).ref_contact for p in (tr.params, off))
    on_walk, off_walk = (_Episode(smpl, model, walk, None, p).ref_contact for p in (tr.params, off))
    assert on_run.sum() > off_run.sum() and np.all(on_run >= off_run)
    np.testing.assert_array_equal(on_walk, off_walk)


def test_a_swinging_leg_brushes_past_the_other(embedded_clip):
    """dash_sad starts mid-stride with the legs' capsules 2 to 5 cm inside each other: a hard contact's
    first impulse stopped the swinging foot (3.8 m/s) within half a frame, the legs' soft contact
    lets it swing on (``SMPLParams.leg_contact_depth``)."""
    from physmodpo_core.skeleton import SMPL_JOINTS

    clip = embedded_clip("dataset-1_dash_sad_001", 6)
    ankle = SMPL_JOINTS.index("left_ankle")
    lag = {}
    for depth in (0.0, 0.1):
        emb = get_registry().create("embodiment", "smpl", {"leg_contact_depth": depth})
        r = _track({}, clip, emb)
        lag[depth] = float(np.linalg.norm(r.motion.positions[2, ankle] - clip.positions[2, ankle]))
    assert lag[0.0] > 0.12  # measured 19 cm two frames in
    assert lag[0.1] < 0.07  # 4.5 cm
