"""The SMPL embodiment: masses, FK against MuJoCo and PyBullet, collapse-and-rest, limits."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
p = pytest.importorskip("pybullet")

from physmodpo_core import get_registry, smpl_skeleton  # noqa: E402
from physmodpo_core.rotations import quat_to_matrix  # noqa: E402
from physmodpo_core.skeleton import Skeleton  # noqa: E402
from physmodpo_core.types import Motion  # noqa: E402
from physmodpo_plugins.embodiments.smpl import SMPLEmbodiment, SMPLParams  # noqa: E402


@pytest.fixture(scope="module")
def emb():
    return SMPLEmbodiment()


@pytest.fixture(scope="module")
def mj(emb):
    return emb.mujoco_model()


@pytest.fixture(scope="module")
def real_motions():
    try:
        from physmodpo_core.data.dataset import load_default

        motions = load_default()
    except Exception as e:  # the embedded dataset is built by the data pipeline
        pytest.skip(f"embedded dataset unavailable: {e}")
    return motions


@pytest.fixture
def pb():
    client = p.connect(p.DIRECT)
    yield client
    p.disconnect(client)


def _random_qpos(emb, n, seed=0):
    rng = np.random.default_rng(seed)
    q = np.tile(emb.rest_qpos(), (n, 1))
    q[:, :3] += rng.normal(scale=0.3, size=(n, 3))
    quat = rng.normal(size=(n, 4))
    q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    q[:, 7:] = rng.uniform(emb.joint_limits[:, 0], emb.joint_limits[:, 1], (n, emb.nu))
    return q


def _mujoco_frames(emb, mj, qpos):
    data = mujoco.MjData(mj)
    ids = [mj.body(emb.body_of_joint[n]).id for n in emb.skeleton.joint_names]
    pos, rot = [], []
    for q in qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(mj, data)
        pos.append(data.xpos[ids].copy())
        rot.append(data.xmat[ids].reshape(-1, 3, 3).copy())
    return np.array(pos), np.array(rot)


def _body_speeds_mujoco(mj, data):
    v = np.zeros(6)
    out = []
    for b in range(1, mj.nbody):
        mujoco.mj_objectVelocity(mj, data, mujoco.mjtObj.mjOBJ_BODY, b, v, 0)
        out.append(np.linalg.norm(v[3:]))
    return np.array(out)


# ----------------------------------------------------------------------------- registration, layout


def test_registered_through_entry_point():
    reg = get_registry()
    assert "smpl" in reg.names("embodiment")
    e = reg.create("embodiment", "smpl", {})
    assert isinstance(e, SMPLEmbodiment) and 60.0 <= e.total_mass <= 80.0


def test_layout(emb, mj):
    assert (mj.nq, mj.nv, mj.nu) == (emb.nq, emb.nv, emb.nu) == (76, 75, 69)
    assert emb.body_names == tuple(mj.body(i).name for i in range(1, mj.nbody))
    assert emb.joint_names == tuple(mj.joint(j).name for j in range(1, mj.njnt))
    assert emb.joint_names == tuple(mj.actuator(a).name for a in range(mj.nu))
    for n, sl in emb.dof_slices.items():
        if n != "pelvis":
            assert [emb.joint_names[k - 7] for k in range(sl.start, sl.stop)] == \
                [f"{n}_{a}" for a in emb.hinge_order[n]]
    assert emb.keypoints == {n: n for n in smpl_skeleton().joint_names}


# ----------------------------------------------------------------------------- masses


def test_mass_human_range_in_both_sims(emb, mj, pb):
    mj_mass = float(mj.body_mass.sum())
    body = emb.load_pybullet(pb)
    pb_mass = sum(p.getDynamicsInfo(body, j, physicsClientId=pb)[0]
                  for j in range(-1, p.getNumJoints(body, physicsClientId=pb)))
    assert 60.0 <= mj_mass <= 80.0
    assert abs(mj_mass - emb.total_mass) < 1e-6
    assert abs(pb_mass - mj_mass) < 1e-6


def test_link_inertias_agree(emb, mj, pb):
    """PyBullet's links have MuJoCo's masses and inertias, less the dummies' share (2 g of the link's mass),
    plus, on the links with rotors, the rotor of their last hinge."""
    from physmodpo_plugins.embodiments._urdf_builder import rotor_inertias

    body = emb.load_pybullet(pb)
    links = emb.pybullet_link_indices(pb, body)
    sizes = rotor_inertias(emb.model, emb.pybullet_rotor_links)
    assert emb.pybullet_rotor_links and max(sizes.values()) > 0.005
    for name, li in links.items():
        b = mj.body(name).id
        dyn = p.getDynamicsInfo(body, li, physicsClientId=pb)
        n_dummy = 0 if name == "pelvis" else 2
        assert abs(dyn[0] + n_dummy * 1e-3 - mj.body_mass[b]) < 1e-6, name
        scale = dyn[0] / mj.body_mass[b]
        want = mj.body_inertia[b] * scale
        if name in emb.pybullet_rotor_links:
            want = want + sizes[next(l for l in emb.model.links if l.name == name).hinges[-1].name]
        np.testing.assert_allclose(np.sort(dyn[2]), np.sort(want), rtol=1e-6, err_msg=name)
    # with one armature on every hinge only the lowest links get rotors, of that armature
    assert {h for h, r in sizes.items() if r > 0} == {f"{s}_{j}_{a}" for s in ("left", "right")
                                                      for j, a in (("foot", "z"), ("hand", "y"))}
    assert max(sizes.values()) == pytest.approx(emb.params.armature)


def _joint_space_inertia(emb, pb):
    """(hinge names, PyBullet's and MuJoCo's (armature included) joint-space inertia diagonals) in the
    rest pose, in :attr:`joint_names` order."""
    body = emb.load_pybullet(pb)
    movable = [j for j in range(p.getNumJoints(body, physicsClientId=pb))
               if p.getJointInfo(body, j, physicsClientId=pb)[2] != p.JOINT_FIXED]
    mass = np.array(p.calculateMassMatrix(body, [0.0] * len(movable), physicsClientId=pb))
    idx = [movable.index(j) for j in emb.pybullet_joint_indices(pb, body)]
    pb_diag = np.diag(mass[6:, 6:])[idx]
    m = emb.mujoco_model()
    d = mujoco.MjData(m)
    d.qpos[:] = emb.rest_qpos()
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return emb.joint_names, pb_diag, np.diag(full)[6:], m.dof_armature[6:]


def test_rotors_give_pybullet_the_armature_of_mujoco(pb):
    """PyBullet has no armature: the rotors on the distal links give their hinges MuJoCo's joint-space
    inertia (armature included) in the rest pose; without rotors
    PyBullet's is MuJoCo's less the armature (to the dummies' grams)."""
    emb = SMPLEmbodiment()
    names, pb_diag, mj_diag, armature = _joint_space_inertia(emb, pb)
    rotor = np.array([n.rsplit("_", 1)[0] in emb.pybullet_rotor_links for n in names])
    assert rotor.sum() == 24  # ankles, toes, wrists, hands: three hinges each
    np.testing.assert_allclose(pb_diag[rotor], mj_diag[rotor], rtol=1e-3, atol=1e-4)
    # the hinges above them carry the rotors too (a body, unlike an armature): a little
    extra = pb_diag[~rotor] - (mj_diag[~rotor] - armature[~rotor])
    assert extra.min() > -1e-3 and extra.max() < 0.045
    bare = SMPLEmbodiment(SMPLParams(pybullet_rotors=""))
    assert not bare.pybullet_rotor_links
    _, pb_bare, mj_bare, arm_bare = _joint_space_inertia(bare, pb)
    np.testing.assert_allclose(pb_bare, mj_bare - arm_bare, rtol=1e-3, atol=1e-4)
    assert np.abs(pb_bare[rotor] - mj_bare[rotor]).min() > 0.015  # what the rotors stand in for


def test_pybullet_rotor_names_are_checked():
    assert SMPLEmbodiment(SMPLParams(pybullet_rotors="left_hand")).pybullet_rotor_links == {"left_hand"}
    assert SMPLEmbodiment(SMPLParams(pybullet_rotors=" foot , hand")).pybullet_rotor_links == {
        "left_foot", "right_foot", "left_hand", "right_hand"}
    with pytest.raises(ValueError, match="pybullet_rotors: no joint named 'toe'"):
        SMPLParams(pybullet_rotors="toe").rotor_links(smpl_skeleton().joint_names)
    with pytest.raises(ValueError, match="pybullet_rotors: no joint named 'pelvis'"):
        SMPLEmbodiment(SMPLParams(pybullet_rotors="pelvis"))
    with pytest.raises(ValueError, match="comma-separated"):
        SMPLParams(pybullet_rotors=["foot"])


# ----------------------------------------------------------------------------- kinematics


def test_qpos_round_trip_exact(emb):
    q = _random_qpos(emb, 200, seed=1)
    m = emb.qpos_to_motion(q, 30.0)
    back = emb.qpos_to_motion(emb.motion_to_qpos(m), 30.0)
    assert np.abs(quat_to_matrix(back.rotations) - quat_to_matrix(m.rotations)).max() < 1e-9
    # inside the limits the angles themselves come back (the middle axis stays within +-pi/2)
    np.testing.assert_allclose(emb.motion_to_qpos(m)[:, 7:], q[:, 7:], atol=1e-9)


def test_fk_matches_mujoco_random_poses(emb, mj):
    q = _random_qpos(emb, 60, seed=2)
    m = emb.qpos_to_motion(q, 30.0)
    pos, rot = _mujoco_frames(emb, mj, q)
    assert np.abs(pos - m.positions).max() < 1e-6
    assert np.abs(rot - m.world_rotations).max() < 1e-6


def test_fk_matches_mujoco_real_motions(emb, mj, real_motions):
    worst = 0.0
    for motion in real_motions[:: max(1, len(real_motions) // 8)]:
        clip = motion.slice(0, min(motion.n_frames, 120))
        pos, _ = _mujoco_frames(emb, mj, emb.motion_to_qpos(clip))
        worst = max(worst, float(np.abs(pos - clip.positions).max()))
    assert worst < 1e-3, f"FK differs by {worst * 1000:.3f} mm"


def test_pybullet_matches_mujoco(emb, mj, pb):
    body = emb.load_pybullet(pb)
    q = _random_qpos(emb, 30, seed=3)
    pos_mj, _ = _mujoco_frames(emb, mj, q)
    worst = 0.0
    for t in range(len(q)):
        emb.pybullet_set_qpos(pb, body, q[t])
        worst = max(worst, float(np.abs(emb.pybullet_body_positions(pb, body) - pos_mj[t]).max()))
        back, _ = emb.pybullet_get_state(pb, body)
        np.testing.assert_allclose(back[7:], q[t, 7:], atol=1e-6)
        np.testing.assert_allclose(back[:3], q[t, :3], atol=1e-6)
        assert abs(abs(np.dot(back[3:7], q[t, 3:7])) - 1.0) < 1e-6
    assert worst < 1e-3, f"PyBullet and MuJoCo body positions differ by {worst * 1000:.3f} mm"


def test_pybullet_velocity_round_trip(emb, pb):
    body = emb.load_pybullet(pb)
    rng = np.random.default_rng(4)
    q = _random_qpos(emb, 1, seed=4)[0]
    qvel = rng.normal(size=emb.nv)
    emb.pybullet_set_qpos(pb, body, q, qvel)
    _, back = emb.pybullet_get_state(pb, body)
    np.testing.assert_allclose(back, qvel, atol=1e-6)


def test_joint_axes_agree_in_pybullet(emb, pb):
    """Rotating one hinge moves the child bodies identically in both simulators."""
    mj = emb.mujoco_model()
    body = emb.load_pybullet(pb)
    for k in range(0, emb.nu, 7):
        q = emb.rest_qpos()
        q[7 + k] = 0.5 * emb.joint_limits[k].sum() + 0.3
        emb.pybullet_set_qpos(pb, body, q)
        pos_mj, _ = _mujoco_frames(emb, mj, q[None])
        assert np.abs(emb.pybullet_body_positions(pb, body) - pos_mj[0]).max() < 1e-6, emb.joint_names[k]


def test_retarget_is_identity(emb):
    m = emb.qpos_to_motion(emb.rest_qpos()[None], 30.0)
    assert emb.retarget(m) is m
    other = Skeleton("other", ("a", "b"), (-1, 0), np.array([[0, 0, 0], [0, 0, 1.0]]))
    with pytest.raises(ValueError):
        emb.retarget(Motion(other, 30.0, np.zeros((1, 3)), np.tile([1.0, 0, 0, 0], (1, 2, 1))))


# ----------------------------------------------------------------------------- rest pose, feet


def test_rest_pose_stands_on_floor(emb, mj):
    data = mujoco.MjData(mj)
    data.qpos[:] = emb.rest_qpos()
    mujoco.mj_forward(mj, data)
    for foot, pts in emb.sole_points.items():
        b = mj.body(foot).id
        world = data.xpos[b] + pts @ data.xmat[b].reshape(3, 3).T
        np.testing.assert_allclose(world[:, 2], 0.0, atol=1e-9, err_msg=foot)
    # contacts at rest: only soles on the floor, no self-contact
    for c in data.contact[:data.ncon]:
        bodies = {mj.body(mj.geom_bodyid[c.geom1]).name, mj.body(mj.geom_bodyid[c.geom2]).name}
        assert "world" in bodies and bodies - {"world"} <= set(emb.feet), bodies


def test_foot_boxes_agree_with_data_pipeline(emb, mj):
    from physmodpo_core.data.retarget import ANKLE_SOLE_HEIGHT, ground_offset
    from physmodpo_core.feet import sole_points

    rest = smpl_skeleton().rest_positions()
    j = smpl_skeleton().index
    sole = -emb.standing_root_height
    assert abs(min(rest[j("left_ankle"), 2], rest[j("right_ankle"), 2]) - sole - ANKLE_SOLE_HEIGHT) < 1e-9
    # the MuJoCo box corners are the shared sole points
    data = mujoco.MjData(mj)
    data.qpos[:] = emb.rest_qpos()
    mujoco.mj_forward(mj, data)
    for name, corners in sole_points(smpl_skeleton()).items():
        b = mj.body(name).id
        world = data.xpos[b] + corners @ data.xmat[b].reshape(3, 3).T
        assert np.allclose(world[:, 2], 0.0, atol=1e-9), name
    # the data pipeline's ground rule puts the rest pose exactly on the floor, and a tilted foot too
    m = emb.qpos_to_motion(emb.rest_qpos()[None], 30.0)
    assert abs(ground_offset(m.positions, m.world_rotations)) < 1e-9
    q = emb.rest_qpos()
    q[emb.dof_slices["left_ankle"].start] = 0.4  # toes down
    m = emb.qpos_to_motion(q[None], 30.0)
    shift = ground_offset(m.positions, m.world_rotations)
    q[2] += shift
    data.qpos[:] = q
    mujoco.mj_forward(mj, data)
    lows = [float((data.xpos[mj.body(n).id] + c @ data.xmat[mj.body(n).id].reshape(3, 3).T)[:, 2].min())
            for n, c in sole_points(smpl_skeleton()).items()]
    assert abs(min(lows)) < 1e-9


# ----------------------------------------------------------------------------- physics


def test_collapse_and_rest_mujoco(emb, mj):
    data = mujoco.MjData(mj)
    data.qpos[:] = emb.rest_qpos()
    for _ in range(int(5.0 / mj.opt.timestep)):
        mujoco.mj_step(mj, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert data.qpos[2] < 0.4
    assert _body_speeds_mujoco(mj, data).max() < 0.5
    # hard contacts stay within 2 cm; the soft ones between the legs within their depth
    soft = {(int(a), int(b)) for a, b in zip(mj.pair_geom1, mj.pair_geom2)}
    hard = [c.dist for c in data.contact[:data.ncon] if (int(c.geom1), int(c.geom2)) not in soft]
    legs = [c.dist for c in data.contact[:data.ncon] if (int(c.geom1), int(c.geom2)) in soft]
    assert min(hard + [0.0]) > -0.02
    assert min(legs + [0.0]) > -emb.params.leg_contact_depth
    assert data.xpos[1:, 2].min() > -0.02


def test_collapse_and_rest_pybullet(emb, pb):
    body = emb.load_pybullet(pb)
    for _ in range(int(5.0 / emb.params.timestep)):
        p.stepSimulation(physicsClientId=pb)
    qpos, qvel = emb.pybullet_get_state(pb, body)
    assert np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))
    assert qpos[2] < 0.4
    n = p.getNumJoints(body, physicsClientId=pb)
    states = p.getLinkStates(body, list(range(n)), computeLinkVelocity=1, physicsClientId=pb)
    assert max(np.linalg.norm(s[6]) for s in states) < 0.5
    assert emb.pybullet_body_positions(pb, body)[:, 2].min() > -0.02
    contacts = p.getContactPoints(bodyA=body, physicsClientId=pb)
    assert min([c[8] for c in contacts] + [0.0]) > -0.02


def _crossed_leg_contacts(emb, client) -> int:
    """Contacts between the left and the right leg in PyBullet, both thighs turned in by 0.2 rad
    (the thighs then 8 cm into each other, the knees 10)."""
    body = emb.load_pybullet(client)
    q = emb.rest_qpos()
    names = list(emb.joint_names)
    q[7 + names.index("left_hip_x")], q[7 + names.index("right_hip_x")] = -0.2, 0.2
    emb.pybullet_set_qpos(client, body, q)
    p.performCollisionDetection(physicsClientId=client)
    links = emb.pybullet_link_indices(client, body)
    left = {links[f"left_{j}"] for j in ("hip", "knee", "ankle", "foot")}
    right = {links[f"right_{j}"] for j in ("hip", "knee", "ankle", "foot")}
    return sum(1 for c in p.getContactPoints(bodyA=body, bodyB=body, physicsClientId=client)
               if {c[3], c[4]} & left and {c[3], c[4]} & right)


def test_pybullet_legs_pass_through_each_other_unless_kept_hard(pb):
    """PyBullet cannot soften a pair of links as MuJoCo does (``leg_contact_depth``): there the legs
    do not collide with each other by default, and collide hard with ``pybullet_leg_contacts`` or a
    zero ``leg_contact_depth``."""
    assert _crossed_leg_contacts(SMPLEmbodiment(SMPLParams()), pb) == 0
    assert _crossed_leg_contacts(SMPLEmbodiment(SMPLParams(pybullet_leg_contacts=True)), pb) >= 4
    assert _crossed_leg_contacts(SMPLEmbodiment(SMPLParams(leg_contact_depth=0.0)), pb) >= 4


def _pressed_legs(depth: float, torque: float) -> float:
    """Deepest left-right leg penetration (m) over 1 s of both hips adducting at ``torque``, no gravity."""
    emb = SMPLEmbodiment(SMPLParams(leg_contact_depth=depth))
    model = mujoco.MjModel.from_xml_string(emb.mjcf())
    model.opt.gravity[:] = 0.0
    data = mujoco.MjData(model)
    data.qpos[:] = emb.rest_qpos()
    left, right = model.actuator("left_hip_x").id, model.actuator("right_hip_x").id
    deepest = 0.0
    for _ in range(int(1.0 / model.opt.timestep)):
        data.ctrl[:] = 0.0
        data.ctrl[left], data.ctrl[right] = -torque, torque  # left hip x < 0 adducts; the right mirrors it
        mujoco.mj_step(model, data)
        for c in data.contact[:data.ncon]:
            a, b = (model.body(model.geom_bodyid[g]).name for g in (c.geom1, c.geom2))
            if {a.split("_")[0], b.split("_")[0]} == {"left", "right"}:
                deepest = max(deepest, -c.dist)
    return deepest


def test_leg_contacts_yield_but_hold(emb, mj):
    legs = [f"{s}_{j}" for s in ("left", "right") for j in ("hip", "knee", "ankle", "foot")]
    pairs = {frozenset((mj.body(mj.geom_bodyid[a]).name, mj.body(mj.geom_bodyid[b]).name))
             for a, b in zip(mj.pair_geom1, mj.pair_geom2)}
    assert pairs == {frozenset((a, b)) for a in legs[:4] for b in legs[4:]}
    np.testing.assert_allclose(mj.pair_solimp[0], [0.0, 0.95, 0.1, 0.8, 4.0])
    hard = mujoco.MjModel.from_xml_string(SMPLEmbodiment(SMPLParams(leg_contact_depth=0.0)).mjcf())
    assert hard.npair == 0
    # a light push sinks the legs into each other by centimetres where a hard contact gives millimetres
    assert _pressed_legs(0.0, 20.0) < 0.005
    assert 0.03 < _pressed_legs(0.1, 20.0) < 0.1
    # both hips at their full torque (300 N m) still do not push the legs through each other
    # (two thigh capsules are 14.4 cm thick together)
    assert _pressed_legs(0.1, 300.0) < 0.12
    with pytest.raises(ValueError, match="leg_contact_depth"):
        SMPLParams(leg_contact_depth=-0.01)


# ----------------------------------------------------------------------------- limits


def test_torque_limits_present(emb, mj):
    np.testing.assert_allclose(mj.actuator_ctrlrange[:, 1], emb.torque_limits)
    np.testing.assert_allclose(mj.actuator_ctrlrange[:, 0], -emb.torque_limits)
    assert np.all(mj.actuator_ctrllimited)
    tau = dict(zip(emb.joint_names, emb.torque_limits))
    for side in ("left", "right"):
        for axis in "xyz":
            assert 200 <= tau[f"{side}_hip_{axis}"] <= 300 and 200 <= tau[f"{side}_knee_{axis}"] <= 300
            assert tau[f"{side}_ankle_{axis}"] >= 100 and tau[f"{side}_shoulder_{axis}"] >= 100
            assert tau[f"{side}_elbow_{axis}"] >= 60 and tau[f"{side}_wrist_{axis}"] <= 50
    doubled = SMPLEmbodiment(SMPLParams(torque_scale=2.0))
    np.testing.assert_allclose(doubled.torque_limits, 2.0 * emb.torque_limits)


def test_joint_limits_human_like(emb, mj):
    lim = dict(zip(emb.joint_names, map(tuple, emb.joint_limits)))
    np.testing.assert_allclose(mj.jnt_range[1:], emb.joint_limits)
    for side in ("left", "right"):
        lo, hi = lim[f"{side}_knee_y"]  # knees bend backwards only
        assert lo > -0.5 and hi > 2.5
        lo, hi = lim[f"{side}_hip_y"]  # hip flexion (negative) much larger than extension
        assert lo < -2.0 and hi < 1.5
    lo, hi = lim["left_elbow_z"]  # elbows bend forward only (mirrored on the right)
    assert lo < -2.5 and hi < 0.5
    assert lim["right_elbow_z"] == (-hi, -lo)
    # every middle axis stays inside +-pi/2 (so the Euler decomposition lands in the range)
    for n, order in emb.hinge_order.items():
        mid = lim[f"{n}_{order[1]}"]
        assert -np.pi / 2 < mid[0] and mid[1] < np.pi / 2, n


def _clipping(emb, motions, joints):
    cols = [k for k, n in enumerate(emb.joint_names) if n.rsplit("_", 1)[0] in joints]
    viol = np.concatenate([emb.limit_violation(emb.motion_to_qpos(m)) for m in motions])[:, cols]
    names = [emb.joint_names[k] for k in cols]
    worst = {names[k]: round(float((viol[:, k] > 0).mean()), 4) for k in np.argsort(-(viol > 0).mean(0))[:6]}
    return float((viol > 0).mean()), float((viol > 0).any(axis=1).mean()), worst


def test_joint_limits_contain_real_data(emb, real_motions, record_property):
    values, frames, worst = _clipping(emb, real_motions, tuple(emb.hinge_order))
    record_property("clipped_share_values", values)
    record_property("clipped_share_frames", frames)
    print(f"\njoint-limit clipping (all joints): {values:.4%} of hinge values, "
          f"{frames:.2%} of frames; most clipped: {worst}")
    # measured on the embedded set: 0.045% of values, 2.3% of frames (mostly elbow x on punches and dances)
    assert values < 0.001
    assert frames < 0.03
