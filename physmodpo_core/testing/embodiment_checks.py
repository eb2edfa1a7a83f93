"""Embodiment contract checks (generic over bodies: SMPL humanoid, G1/H1 robots...).

Each check takes the built plugin and its :class:`PluginInfo` and stays under
about 2 s. The checks rely only on the :class:`~physmodpo_core.interfaces.Embodiment`
protocol, plus these optional attributes when a plugin has them:

* ``body_of_joint`` (skeleton joint -> MuJoCo body; default: same name),
* ``rest_qpos()`` (the standing pose; default: the MJCF's ``qpos0``),
* ``standing_root_height``.

Motions: real ones from :func:`physmodpo_core.data.dataset.load_default` (retargeted
with ``plugin.retarget``) whenever the embedded dataset exists; random poses
inside the joint ranges only when it does not.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..diagnostics import body_ids, fk_error, lowest_point, passive_drop
from . import check

#: Tolerances.
FK_TOL = 1e-3  # m, simulator body positions vs Motion.positions
ROT_TOL = 1e-9  # rotation-matrix entries after a qpos round trip
FLOOR_TOL = 2e-3  # m, lowest point of the rest pose vs z = 0
SETTLE_SECONDS = 3.0  # simulated, zero torque, MuJoCo
SETTLE_SPEED = 0.5  # m/s
SINK_TOL = 0.02  # m below the floor


@lru_cache(maxsize=1)
def _real_motions():
    """A few short real clips (30 fps), or ``()`` when the dataset is absent."""
    try:
        from ..data.dataset import load_default

        motions = load_default()
    except Exception:
        return ()
    picked = []
    for m in motions[:: max(1, len(motions) // 4)][:4]:
        picked.append(m.slice(0, min(m.n_frames, 90)))
    return tuple(picked)


def _sample_frames(motion, n: int = 30):
    if motion.n_frames <= n:
        return motion
    idx = np.linspace(0, motion.n_frames - 1, n).round().astype(int)
    return motion.replace(root_pos=motion.root_pos[idx], rotations=motion.rotations[idx], extras={})


@lru_cache(maxsize=8)
def _compiled(xml: str):
    import mujoco

    return mujoco.MjModel.from_xml_string(xml)


def _model(plugin):
    return _compiled(plugin.mjcf())


def _rest_qpos(plugin, model) -> np.ndarray:
    if hasattr(plugin, "rest_qpos"):
        return np.asarray(plugin.rest_qpos(), dtype=np.float64)
    return np.array(model.qpos0)


def _random_qpos(plugin, model, n: int, seed: int = 0) -> np.ndarray:
    """Random poses: rest root, random root yaw/tilt, hinge angles uniform in their ranges."""
    import mujoco

    rng = np.random.default_rng(seed)
    q = np.tile(_rest_qpos(plugin, model), (n, 1))
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        if model.jnt_type[j] == int(mujoco.mjtJoint.mjJNT_FREE):
            quat = rng.normal(size=(n, 4))
            q[:, adr + 3:adr + 7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        elif model.jnt_type[j] in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
            q[:, adr] = rng.uniform(lo, hi, n)
    return q


def _test_motions(plugin, model):
    """``(list of (motion, qpos)), source)`` with ``source`` "real" or "random"."""
    real = _real_motions()
    if real:
        out = []
        for m in real:
            m = _sample_frames(plugin.retarget(m))
            out.append((m, np.asarray(plugin.motion_to_qpos(m))))
        return out, "real"
    q = _random_qpos(plugin, model, 40)
    return [(plugin.qpos_to_motion(q, 30.0), q)], "random"


@check("embodiment")
def check_mjcf_compiles(plugin, info):
    """The MJCF compiles; one actuator per entry of ``joint_names``, in that order."""
    import mujoco

    model = _model(plugin)
    assert model.nu == len(plugin.joint_names), f"{model.nu} actuators for {len(plugin.joint_names)} joint names"
    acted = []
    for a in range(model.nu):
        if model.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_JOINT):
            acted.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0]))
        else:
            acted.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a))
    assert tuple(acted) == tuple(plugin.joint_names), "actuator order differs from joint_names"
    assert any(model.geom_bodyid[g] == 0 for g in range(model.ngeom)), "no floor geom in the world body"


@check("embodiment")
def check_deterministic_mjcf(plugin, info):
    """The same params give byte-identical MJCF, twice and from a fresh build."""
    first = plugin.mjcf()
    assert plugin.mjcf() == first, "mjcf() differs between two calls"
    fresh = info.load_factory()(info.default_params())
    assert fresh.mjcf() == first, "a freshly built plugin gives a different MJCF"


@check("embodiment")
def check_mass_positive(plugin, info):
    """``total_mass`` is positive, finite and equals the MuJoCo model's mass."""
    m = float(plugin.total_mass)
    assert np.isfinite(m) and m > 0, f"total_mass is {m}"
    sim = float(_model(plugin).body_mass.sum())
    assert abs(sim - m) <= 1e-6 * m + 1e-9, f"total_mass {m} kg but the MJCF holds {sim} kg"


@check("embodiment")
def check_keypoints_exist(plugin, info):
    """Every keypoint maps an SMPL joint name to an existing MuJoCo body."""
    import mujoco

    from ..skeleton import SMPL_JOINTS

    model = _model(plugin)
    assert plugin.keypoints, "no keypoints"
    for smpl_name, body in plugin.keypoints.items():
        assert smpl_name in SMPL_JOINTS, f"keypoint key {smpl_name!r} is not an SMPL joint"
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) >= 0, f"keypoint body {body!r} missing"
    body_ids(plugin, model)


@check("embodiment")
def check_feet_exist(plugin, info):
    """``feet`` and ``end_effectors`` are non-empty lists of existing bodies."""
    import mujoco

    model = _model(plugin)
    assert plugin.feet, "no feet"
    assert plugin.end_effectors, "no end effectors"
    for body in tuple(plugin.feet) + tuple(plugin.end_effectors):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body) >= 0, f"body {body!r} missing"


@check("embodiment")
def check_qpos_round_trip(plugin, info):
    """motion -> qpos -> motion keeps root and joint rotations (1e-9) and positions (1e-6 m)."""
    from ..rotations import quat_to_matrix

    model = _model(plugin)
    for motion, qpos in _test_motions(plugin, model)[0]:
        assert qpos.shape == (motion.n_frames, model.nq), f"qpos shape {qpos.shape}, expected (T, {model.nq})"
        back = plugin.qpos_to_motion(qpos, motion.fps)
        err = np.abs(quat_to_matrix(back.rotations) - quat_to_matrix(motion.rotations)).max()
        assert err < ROT_TOL, f"{motion.name or 'motion'}: rotations differ by {err:.2e} after a round trip"
        assert np.abs(back.root_pos - motion.root_pos).max() < 1e-9, "root positions differ after a round trip"
        again = np.asarray(plugin.motion_to_qpos(back))
        err = np.abs(plugin.qpos_to_motion(again, motion.fps).positions - motion.positions).max()
        assert err < 1e-6, f"positions differ by {err:.2e} m after two round trips"


@check("embodiment")
def check_fk_matches_sim(plugin, info):
    """MuJoCo body positions (mj_kinematics on motion_to_qpos) match Motion.positions to 1 mm."""
    model = _model(plugin)
    motions, source = _test_motions(plugin, model)
    worst = fk_error(plugin, [m for m, _ in motions], model)
    assert worst < FK_TOL, f"MuJoCo and skeleton FK differ by {worst * 1000:.2f} mm on {source} motions"


@check("embodiment")
def check_rest_pose_on_floor(plugin, info):
    """In the rest pose the lowest point of the body touches z = 0 (within 2 mm)."""
    import mujoco

    model = _model(plugin)
    data = mujoco.MjData(model)
    data.qpos[:] = _rest_qpos(plugin, model)
    mujoco.mj_forward(model, data)
    low = lowest_point(model, data)
    assert abs(low) < FLOOR_TOL, f"lowest point of the rest pose is {low * 1000:.1f} mm from the floor"
    h = getattr(plugin, "standing_root_height", None)
    if h is not None and model.jnt_type[0] == int(mujoco.mjtJoint.mjJNT_FREE):
        assert abs(data.qpos[2] - h) < 1e-9, "rest_qpos root height differs from standing_root_height"


@check("embodiment")
def check_unactuated_settles(plugin, info):
    """With zero torque from the rest pose (MuJoCo), the body comes to rest: finite, slow, not sunk."""
    report = passive_drop(plugin, "mujoco", SETTLE_SECONDS, _model(plugin))
    assert report.finite, "NaN in the state"
    assert report.max_speed < SETTLE_SPEED, f"still moving at {report.max_speed:.2f} m/s after {SETTLE_SECONDS} s"
    assert report.lowest > -SINK_TOL, f"a body is {-report.lowest * 1000:.0f} mm below the floor"


@check("embodiment")
def check_pybullet_loads(plugin, info):
    """load_pybullet gives as many movable joints as MuJoCo hinges/slides, and 0.5 s of passive stepping stays finite."""
    import mujoco
    import pybullet as p

    model = _model(plugin)
    n_dof = sum(1 for j in range(model.njnt) if model.jnt_type[j] in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                                                     int(mujoco.mjtJoint.mjJNT_SLIDE)))
    client = p.connect(p.DIRECT)
    try:
        body = plugin.load_pybullet(client)
        assert body >= 0, f"load_pybullet returned {body}"
        movable = [j for j in range(p.getNumJoints(body, physicsClientId=client))
                   if p.getJointInfo(body, j, physicsClientId=client)[2] != p.JOINT_FIXED]
        assert len(movable) == n_dof, f"PyBullet has {len(movable)} movable joints, MuJoCo {n_dof}"
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(model.opt.timestep, physicsClientId=client)
        for _ in range(int(round(0.5 / model.opt.timestep))):
            p.stepSimulation(physicsClientId=client)
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
        assert np.all(np.isfinite(pos)) and abs(pos[2]) < 5.0, f"PyBullet base went to {pos}"
    finally:
        p.disconnect(client)
