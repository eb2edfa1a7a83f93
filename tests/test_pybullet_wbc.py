"""The PyBullet plant of ``pybullet-wbc``: bounded velocity motors on the compound-joint SMPL body."""

import numpy as np
import pytest

from physmodpo_core import get_registry


def _plant(emb_name, **params):
    from physmodpo_plugins.trackers.mujoco_wbc import WBCParams
    from physmodpo_plugins.trackers.pybullet_wbc import PyBulletWBC, _PyBulletPlant

    reg = get_registry()
    emb = reg.create("embodiment", emb_name, {})
    p = WBCParams(**params)
    model, _, _ = PyBulletWBC(p)._model(emb)
    return _PyBulletPlant(emb, model, p.physics_hz, p.pb_motor_share, p.pb_solver_iterations)


def test_motor_share_keeps_the_total_torque_within_the_limits():
    """The motor's force cap and the controller's torque cap add up to the embodiment's torque limit;
    only the SMPL body (1 g links between the hinges of its compound joints) gets motors."""
    with pytest.raises(ValueError, match="pb_motor_share"):
        _plant("smpl", pb_motor_share=1.0)
    smpl = _plant("smpl")
    try:
        assert smpl.motor_share == 0.05
        np.testing.assert_allclose(np.asarray(smpl.motor_force) + smpl.tau_cap, smpl.tau_max)
    finally:
        smpl.close()
    g1 = _plant("unitree-g1")
    try:
        assert g1.motor_share == 0.0
        np.testing.assert_array_equal(g1.tau_cap, g1.tau_max)
    finally:
        g1.close()


def test_standing_clip_that_rang_up_with_the_torque_held_alone():
    """guide_feminine_001 starts with the legs' capsules deep in each other: with the torque held alone
    between control steps PyBullet's contact impulses spun the toes to its 100 rad/s cap and the body
    fell within a few frames; with the motors it stands and tracks the first second. (That was without
    the rotors on the distal links, as here; with them the right toe still spins up after 7 control
    steps and this clip falls at frame 4, the one test clip they lose.)"""
    from physmodpo_core.data.dataset import load_default

    clip = next(m for m in load_default("test") if m.name.startswith("dataset-1_guide_feminine_001")).slice(0, 30)
    emb = get_registry().create("embodiment", "smpl", {"pybullet_rotors": ""})
    held = get_registry().create("tracker", "pybullet-wbc", {"pb_motor_share": 0.0, "pb_solver_iterations": 50})
    r = held.track(clip, emb)
    assert not r.success and r.failure_frame < 10
    r = get_registry().create("tracker", "pybullet-wbc", {}).track(clip, emb)
    assert r.success, r.failure_reason
    assert np.mean(r.diagnostics["body_pos_error"]) < 0.05


def test_the_rotors_hold_a_walk_that_fell_without_them():
    """walk-left_old_001: without the rotors that stand in for the armature on the distal links, the
    PyBullet body falls within its first 2 s (at frame 29 of this slice, 47 of the whole clip: PyBullet
    amplifies the rounding-level differences the slice's end makes); with them it walks them (and the
    whole clip). That is at 10 constraint-solver iterations, the default when the rotors came; at
    PyBullet's 50, the default now, the bare body walks this slice too (over the 44 test clips the
    rotors still hold 30 reactively against 19)."""
    from physmodpo_core.data.dataset import load_default

    clip = next(m for m in load_default("test") if m.name.startswith("dataset-1_walk-left_old_001")).slice(0, 61)
    tracker = get_registry().create("tracker", "pybullet-wbc", {"pb_solver_iterations": 10})
    bare = tracker.track(clip, get_registry().create("embodiment", "smpl", {"pybullet_rotors": ""}))
    assert not bare.success and bare.failure_frame < 55, (bare.failure_reason, bare.failure_frame)
    r = tracker.track(clip, get_registry().create("embodiment", "smpl", {}))
    assert r.success, r.failure_reason
    assert np.mean(r.diagnostics["body_pos_error"]) < 0.06


def test_lookahead_rolls_out_in_the_embodiments_own_mujoco_model():
    """The controller's view of PyBullet has no armature (PyBullet's URDF bodies have none); the
    lookahead's rollouts keep the embodiment's MuJoCo model, where the low-level PD is stable."""
    from physmodpo_plugins.trackers.pybullet_wbc import PyBulletWBC

    emb = get_registry().create("embodiment", "smpl", {})
    tr = PyBulletWBC()
    synced, _, _ = tr._model(emb)
    rollout = tr._rollout_model(emb, synced)
    assert rollout is not synced and rollout is tr._rollout_model(emb, synced)
    assert np.all(synced.dof_armature == 0) and np.all(rollout.dof_armature[6:] > 0)
    assert rollout.opt.timestep == synced.opt.timestep and rollout.nv == synced.nv


def _pybullet_joint_mass_matrix(emb, client, body, qpos):
    """PyBullet's joint-space mass matrix (hinges only, in MuJoCo's order) of ``emb`` at MuJoCo ``qpos``."""
    import pybullet as pb

    movable = [j for j in range(pb.getNumJoints(body, physicsClientId=client))
               if pb.getJointInfo(body, j, physicsClientId=client)[2] != pb.JOINT_FIXED]
    idx = [movable.index(j) for j in emb.pybullet_joint_indices(client, body)]
    q = [0.0] * len(movable)
    for k, i in enumerate(idx):
        q[i] = float(qpos[7 + k])
    full = np.array(pb.calculateMassMatrix(body, q, physicsClientId=client))
    return full[6:, 6:][np.ix_(idx, idx)]


@pytest.mark.parametrize("rotors", ["ankle,foot,wrist,hand", ""])
def test_the_controllers_view_has_pybullets_inertia(rotors):
    """With or without the rotors that stand in for the armature, the MuJoCo model the controller computes
    PyBullet's dynamics with has PyBullet's joint-space inertia (to the grams of the dummy links) in random
    poses, and asking for it again does not add the rotors twice."""
    import mujoco
    import pybullet as pb

    from physmodpo_plugins.trackers.pybullet_wbc import PyBulletWBC

    emb = get_registry().create("embodiment", "smpl", {"pybullet_rotors": rotors})
    tr = PyBulletWBC()
    model, _, _ = tr._model(emb)
    inertia = model.body_inertia.copy()
    assert tr._model(emb)[0] is model
    np.testing.assert_array_equal(model.body_inertia, inertia)
    toe = model.body("left_foot").id
    assert (inertia[toe] - emb.mujoco_model().body_inertia[toe]).min() > (0.015 if rotors else -1e-12)
    assert np.all(model.dof_armature == 0)
    data = mujoco.MjData(model)
    client = pb.connect(pb.DIRECT)
    try:
        body = emb.load_pybullet(client)
        rng = np.random.default_rng(3)
        for _ in range(3):
            q = emb.rest_qpos()
            q[7:] = rng.uniform(-0.5, 0.5, emb.nu)
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            full = np.zeros((model.nv, model.nv))
            mujoco.mj_fullM(model, data, full)
            np.testing.assert_allclose(_pybullet_joint_mass_matrix(emb, client, body, q), full[6:, 6:], atol=2.5e-3)
    finally:
        pb.disconnect(client)


@pytest.mark.parametrize("tracker", ["mujoco-wbc", "pybullet-wbc"])
def test_trackers_report_the_time_spent_in_the_simulator(tracker):
    """``physics_seconds``: the wall time inside the simulator's step functions, a part of the track's
    wall time and of every control step (what ``benchmarks/track_real.py`` divides the cost by)."""
    from physmodpo_core.data.dataset import load_default

    reg = get_registry()
    emb = reg.create("embodiment", "smpl", {})
    r = reg.create("tracker", tracker, {}).track(load_default("test")[0].slice(0, 8), emb)
    assert r.success
    assert 0.0 < r.info["physics_seconds"] < r.info["wall_seconds"]
    assert r.info["physics_seconds"] + r.info["controller_seconds"] < r.info["wall_seconds"]
