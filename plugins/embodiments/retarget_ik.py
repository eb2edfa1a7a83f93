"""Retarget SMPL motions to a robot embodiment by keypoint inverse kinematics (mink), and export them.

Method (:func:`retarget_to_robot`)
----------------------------------
1. **Scale.** ``s`` = robot leg length / SMPL leg length (hip -> knee -> ankle,
   rest poses). Pelvis, hips, knees, ankles and toes are scaled about the world
   origin (``s * p``: the floor stays at z = 0). The upper body is scaled per
   segment: the target of spine, shoulders, elbows and wrists is its parent's
   target plus the SMPL segment (pelvis->spine, pelvis->shoulder,
   shoulder->elbow, elbow->wrist) times the robot/SMPL length ratio of that
   segment, so the short robot arms reach the direction of the human arms.
   Each leg's targets (hip, knee, ankle, toe) then move sideways along the human
   pelvis's lateral axis by half the difference between the robot's hip width and
   the scaled human's (:data:`HIP_WIDTH`), so the robot's feet keep its own hips'
   distance instead of the human's.
   Ankle and toe targets are raised/lowered by the difference between the
   robot's and the scaled human's ankle (toe) height above the sole.
2. **Contacts.** A human foot is in stance where its sole (the data
   pipeline's model: ankle - 8 cm, toe - 2 cm) is within :data:`CONTACT_HEIGHT`
   of the floor and the foot moves slower than :data:`CONTACT_SPEED`; runs
   shorter than 3 frames are dropped. During a stance run the foot's target is
   fixed: the run's mean position, sole height on the floor, flat with the
   run's mean heading (no sliding, no penetration), with a higher weight.
3. **IK.** mink frame tasks on every matched keypoint (position; orientation
   for pelvis, torso (from SMPL ``spine3``) and feet -- the rest frames of both
   skeletons are world-aligned, so a world rotation ``S`` of the human joint maps
   to ``S @ B`` for the robot body with rest rotation ``B``), a weak posture task
   towards the robot's standing pose, the configuration limit (joint ranges);
   :data:`ITERS` QP iterations per frame (daqp), warm-started from the previous
   frame (the first frame gets :data:`FIRST_ITERS`), and a horizontal
   centre-of-mass task (:data:`COM_COST`): the robot's CoM at the scaled human CoM
   (the SMPL humanoid's mass distribution), so the robot stands over its feet
   where the human did. Angles are finally clipped to the joint ranges.
   **Supported CoM** (``com_support``, :func:`_supported_com`): that target is
   first shifted horizontally where its zero-moment point (point mass) would lie
   outside what the robot's feet on the floor can hold: the hull of their soles
   at their targets, each cut to where its ankle pitch torque carries its share of
   the weight. The H1's 40 N m ankles hold its 51 kg only 8 cm ahead of the ankle
   on one foot (its toes reach 14 cm), so a human's forward lean on a robot's short
   feet is taken back over them; and a human's narrow walk on the H1's wide hips
   gets the sway that carries the point from foot to foot. The shift is the
   cart-table model's (:func:`physmodpo_core.support.supported_shift`), solved over the whole clip.
   Near a flight phase (a run) the point is not moved.
4. **Ground.** On frames where a foot is in stance the root is shifted
   vertically so the lowest sole point is at z = 0; in between the shift is
   interpolated and never lets a sole below the floor.

``meta["retarget_error_m"]``: mean distance between the robot keypoints and
their (scaled) targets over frames and keypoints, after the ground shift.

Export (:func:`write_csv`, :func:`write_npz`): Unitree-style CSV, one row per
frame, no header: ``base x y z, base quaternion x y z w, joint angles (actuator
order)`` -- 36 columns for the G1, 26 for the H1; and npz with ``qpos``,
``fps``, ``joint_names``, ``base_pos``, ``base_quat_xyzw``. Both are written
atomically (temporary file + rename).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from physmodpo_core.npzio import atomic_write
from physmodpo_core.support import CART_SMOOTH, FLIGHT_GUARD_S, ZMP_EDGE_FRAMES, ZMP_SMOOTH_FRAMES

__all__ = ["retarget_to_robot", "write_csv", "read_csv", "write_npz", "read_npz", "foot_contacts",
           "ITERS", "FIRST_ITERS", "CONTACT_HEIGHT", "CONTACT_SPEED", "COM_COST", "COM_MARGIN",
           "ANKLE_TORQUE_SHARE", "ZMP_SMOOTH_FRAMES", "ZMP_EDGE_FRAMES", "CART_SMOOTH", "FLIGHT_GUARD_S",
           "HIP_WIDTH", "human_com"]

ITERS = 10
FIRST_ITERS = 60
#: weight of the horizontal centre-of-mass task: the robot's CoM at the scaled human CoM, so that
#: it stands over its feet where the human did (a robot's heavy torso on human proportions otherwise
#: leans the CoM ahead of its toes: the H1 standing pose had it 5 cm in front of its support)
COM_COST = 50.0  # (at 5 the IK left the H1's CoM 2 to 8 cm off its target on standing clips)
#: the centre-of-mass target's zero-moment point is kept this far inside the feet's support, m
COM_MARGIN = 0.02
#: ... and within the part of each sole where this share of its ankle's pitch torque limit holds the
#: weight on it (the H1's 40 N m ankles carry its 51 kg only 8 cm ahead of the ankle on one foot)
ANKLE_TORQUE_SHARE = 0.7
# (the zero-moment point's smoothing, free edge frames, shift smoothness and flight guard:
# :mod:`physmodpo_core.support`, shared with the trackers' ``support_shift``)
#: share of the difference between the robot's hip width and the scaled human's by which each leg's
#: targets (hip, knee, ankle, toe) move sideways, along the human pelvis's lateral axis (0 = the
#: human's foot placement). The H1's hips are 41 cm apart and the G1's 23, the scaled human's 13 to
#: 15: at the human's placement a robot stands and walks knock-kneed on feet a few cm apart (the
#: H1's feet 5 cm apart on byebye_happy, tipping it over sideways). With lookahead, 1 against 0:
#: H1 0.80 -> 0.84 (seed 1: 0.82), G1 0.91 / 0.84 -> 0.91 / 0.91 at seeds 0 / 1
HIP_WIDTH = 1.0
CONTACT_HEIGHT = 0.05  # m, human sole above the floor
CONTACT_SPEED = 0.6  # m/s, human foot speed


def _smpl_sole_heights() -> tuple[float, float]:
    """(ankle, toe base) heights of the SMPL foot joints above a flat sole (:mod:`physmodpo_core.feet`)."""
    from physmodpo_core.feet import rest_sole_heights
    from physmodpo_core.skeleton import smpl_skeleton

    h = rest_sole_heights(smpl_skeleton())
    return min(h["left_ankle"], h["right_ankle"]), min(h["left_foot"], h["right_foot"])


#: Upper-body keypoints and the keypoint their target hangs from.
_UPPER_PARENT = {"spine1": "pelvis", "spine3": "pelvis", "neck": "pelvis", "head": "pelvis",
                 "left_shoulder": "pelvis", "right_shoulder": "pelvis",
                 "left_elbow": "left_shoulder", "right_elbow": "right_shoulder",
                 "left_wrist": "left_elbow", "right_wrist": "right_elbow",
                 "left_hand": "left_wrist", "right_hand": "right_wrist"}
#: Position weights per SMPL joint (default 1).
_POS_W = {"pelvis": 2.0, "left_ankle": 3.0, "right_ankle": 3.0, "left_foot": 1.0, "right_foot": 1.0,
          "left_hip": 0.5, "right_hip": 0.5, "spine1": 0.3}
_STANCE_W = 5.0  # multiplies foot weights in stance


def _smooth_runs(c: np.ndarray, min_len: int = 3) -> np.ndarray:
    """``c`` without its runs of True shorter than ``min_len``."""
    c = c.copy()
    for t, e in _runs(c):
        if e - t < min_len:
            c[t:e] = False
    return c


def foot_contacts(positions: np.ndarray, fps: float, max_speed: float = CONTACT_SPEED) -> np.ndarray:
    """(T, 2) bool stance flags (left, right) of an SMPL motion's joint positions (T, 24, 3).

    A foot is in stance where its sole is within :data:`CONTACT_HEIGHT` of the floor and it moves
    slower than ``max_speed`` (``inf``: every foot on the floor, a landing or pushing-off one too).
    """
    from physmodpo_core.skeleton import SMPL_JOINTS

    J = {n: i for i, n in enumerate(SMPL_JOINTS)}
    out = np.zeros((positions.shape[0], 2), dtype=bool)
    ankle_sole, toe_sole = _smpl_sole_heights()
    for k, s in enumerate(("left", "right")):
        a, t = positions[:, J[f"{s}_ankle"]], positions[:, J[f"{s}_foot"]]
        h = np.minimum(a[:, 2] - ankle_sole, t[:, 2] - toe_sole)
        mid = 0.5 * (a + t)
        v = np.gradient(mid, axis=0) * fps if len(mid) > 1 else np.zeros_like(mid)
        out[:, k] = _smooth_runs((h < CONTACT_HEIGHT) & (np.linalg.norm(v, axis=1) < max_speed))
    return out


def _runs(c: np.ndarray):
    t = 0
    while t < len(c):
        if c[t]:
            e = t
            while e < len(c) and c[e]:
                e += 1
            yield t, e
            t = e
        else:
            t += 1


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _robot_points(robot, model, data):
    """SMPL joint -> (kind, id, rest world position at qpos0) for every matched point."""
    import mujoco

    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    pts = {}
    for smpl, body in robot.keypoints.items():
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        pts[smpl] = ("body", body, b, np.array(data.xpos[b]))
    for smpl, site in robot.spec.ik_points.items():
        s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
        pts[smpl] = ("site", site, s, np.array(data.site_xpos[s]))
    return pts


@lru_cache(maxsize=1)
def _smpl_body():
    """The default SMPL humanoid and its compiled MuJoCo model (built once per process)."""
    from .smpl import SMPLEmbodiment

    smpl = SMPLEmbodiment()
    return smpl, smpl.mujoco_model()


def human_com(motion) -> np.ndarray:
    """(T, 3) whole-body centre of mass of an SMPL motion, from the SMPL humanoid's mass distribution."""
    import mujoco

    smpl, model = _smpl_body()
    data = mujoco.MjData(model)
    qpos = smpl.motion_to_qpos(motion)
    out = np.zeros((motion.n_frames, 3))
    for t in range(motion.n_frames):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        out[t] = data.subtree_com[1]
    return out


def retarget_to_robot(robot, motion, *, iters: int = ITERS, first_iters: int = FIRST_ITERS,
                      solver: str = "daqp", posture_cost: float = 0.02, com_cost: float = COM_COST,
                      com_support: bool = True, hip_width: float = HIP_WIDTH):
    """Retarget an SMPL :class:`~physmodpo_core.types.Motion` to ``robot`` (a :class:`._robot.RobotEmbodiment`).

    Returns the robot motion at 30 fps with ``extras["qpos"]`` (T, nq) and
    ``extras["foot_contact"]`` (T, 2), and ``meta`` holding ``retarget_error_m``,
    ``retarget_scale``, ``joint_limit_hits`` (frames x joints within 1e-3 rad of a
    limit), ``retarget_seconds``, ``retarget_robot``.
    """
    import time

    import mink
    import mujoco

    from physmodpo_core.rotations import matrix_to_quat
    from physmodpo_core.skeleton import SMPL_JOINTS
    from physmodpo_core.types import CANONICAL_FPS

    t0 = time.perf_counter()
    if not hip_width >= 0:
        raise ValueError(f"hip_width must be >= 0, got {hip_width}")
    if tuple(motion.skeleton.joint_names) != SMPL_JOINTS:
        raise ValueError(f"motion {motion.name!r} is on skeleton {motion.skeleton.name!r}; "
                         f"{robot.name} retargets SMPL motions only")
    motion = motion.resample(CANONICAL_FPS)
    P, R = motion.positions, motion.world_rotations
    T = motion.n_frames
    J = {n: i for i, n in enumerate(SMPL_JOINTS)}
    model = robot.ik_model
    data = mujoco.MjData(model)
    pts = _robot_points(robot, model, data)
    smpl_rest = motion.skeleton.rest_positions()

    def rlen(a, b):
        return float(np.linalg.norm(pts[a][3] - pts[b][3]))

    def hlen(a, b):
        return float(np.linalg.norm(smpl_rest[J[a]] - smpl_rest[J[b]]))

    legs = [(s + "_hip", s + "_knee") for s in ("left", "right")] + [(s + "_knee", s + "_ankle") for s in ("left", "right")]
    scale = sum(rlen(a, b) for a, b in legs) / sum(hlen(a, b) for a, b in legs)

    # ---------------------------------------------------------------- position targets
    names = [n for n in SMPL_JOINTS if n in pts]
    targ = {}
    for n in names:
        if n not in _UPPER_PARENT:
            targ[n] = scale * P[:, J[n]]
    for n in names:  # SMPL_JOINTS order puts parents first
        if n in _UPPER_PARENT:
            par = _UPPER_PARENT[n]
            while par not in pts:
                par = _UPPER_PARENT.get(par, "pelvis")
            ratio = rlen(n, par) / max(hlen(n, par), 1e-6)
            targ[n] = targ[par] + ratio * (P[:, J[n]] - P[:, J[par]])
    if hip_width and "left_hip" in pts and "right_hip" in pts:
        widen = 0.5 * hip_width * (float(pts["left_hip"][3][1] - pts["right_hip"][3][1])
                                   - scale * float(smpl_rest[J["left_hip"], 1] - smpl_rest[J["right_hip"], 1]))
        lateral = R[:, J["pelvis"], :, 1].copy()  # the pelvis's left axis (rest frames world-aligned)
        lateral[:, 2] = 0.0
        lateral /= np.maximum(np.linalg.norm(lateral, axis=1, keepdims=True), 1e-9)
        for side, sign in (("left", 1.0), ("right", -1.0)):
            for j in ("hip", "knee", "ankle", "foot"):
                if f"{side}_{j}" in targ:
                    targ[f"{side}_{j}"] = targ[f"{side}_{j}"] + sign * widen * lateral
    # feet: sole heights
    sole_z = {f: float(np.min(robot.sole_points[f][:, 2])) for f in robot.feet}
    side_foot = {}
    ankle_sole, toe_sole = _smpl_sole_heights()
    for s in ("left", "right"):
        foot = robot.keypoints.get(f"{s}_ankle")
        side_foot[s] = foot
        ankle_h = -sole_z[foot]  # robot foot origin above its sole (rest frames world-aligned)
        targ[f"{s}_ankle"] = targ[f"{s}_ankle"] + np.array([0, 0, ankle_h - scale * ankle_sole])
        if f"{s}_foot" in targ:
            toe_h = float(pts[f"{s}_foot"][3][2] - pts[f"{s}_ankle"][3][2]) + ankle_h
            targ[f"{s}_foot"] = targ[f"{s}_foot"] + np.array([0, 0, toe_h - scale * toe_sole])
    contacts = foot_contacts(P, motion.fps)

    # ---------------------------------------------------------------- orientation targets
    rest_rot = {}
    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    for body in {robot.keypoints["pelvis"], robot.spec.torso or robot.keypoints["pelvis"], *side_foot.values()}:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        rest_rot[body] = np.array(data.xmat[b]).reshape(3, 3)
    orient = {robot.keypoints["pelvis"]: R[:, J["pelvis"]] @ rest_rot[robot.keypoints["pelvis"]]}
    if robot.spec.torso:
        orient[robot.spec.torso] = R[:, J["spine3"]] @ rest_rot[robot.spec.torso]
    foot_w = {s: np.ones(T) for s in ("left", "right")}
    for k, s in enumerate(("left", "right")):
        foot = side_foot[s]
        orient[foot] = R[:, J[f"{s}_ankle"]] @ rest_rot[foot]
        toe_key = f"{s}_foot"
        for a, e in _runs(contacts[:, k]):
            d = (P[a:e, J[f"{s}_foot"]] - P[a:e, J[f"{s}_ankle"]])[:, :2].mean(axis=0)
            yaw = float(np.arctan2(d[1], d[0]))
            flat = _yaw_matrix(yaw) @ rest_rot[foot]
            orient[foot][a:e] = flat
            mean_a = targ[f"{s}_ankle"][a:e].mean(axis=0)
            mean_a[2] = -sole_z[foot]
            # the toe target follows the flat foot so the two agree
            if toe_key in targ:
                site_rest = pts[toe_key][3] - pts[f"{s}_ankle"][3]
                targ[toe_key][a:e] = mean_a + _yaw_matrix(yaw) @ site_rest
            targ[f"{s}_ankle"][a:e] = mean_a
            foot_w[s][a:e] = _STANCE_W

    # ---------------------------------------------------------------- mink problem
    cfg = mink.Configuration(model)
    tasks, updates = [], []
    for n in names:
        kind, frame, _, _ = pts[n]
        body_orient = orient.get(frame) if kind == "body" else None
        ocost = 0.0
        if body_orient is not None:
            ocost = 1.0 if frame in side_foot.values() else 0.5
        task = mink.FrameTask(frame, kind, position_cost=_POS_W.get(n, 1.0), orientation_cost=ocost,
                              lm_damping=1.0)
        tasks.append(task)
        side = n.split("_")[0] if n.endswith(("_ankle", "_foot")) else None
        updates.append((task, n, body_orient, side, _POS_W.get(n, 1.0), ocost))
    for frame in orient:  # oriented bodies without a position keypoint (e.g. a torso on no SMPL joint)
        if frame not in {pts[n][1] for n in names}:
            task = mink.FrameTask(frame, "body", position_cost=0.0, orientation_cost=0.5, lm_damping=1.0)
            tasks.append(task)
            updates.append((task, None, orient[frame], None, 0.0, 0.5))
    com_task = None
    if com_cost > 0:
        com_targ = scale * human_com(motion)
        if com_support:
            # every foot on the floor may carry weight (a walk's double support is mostly feet landing
            # or pushing off, which the stance flags leave out); stance feet are at their targets
            touching = foot_contacts(P, motion.fps, max_speed=np.inf)
            com_targ = _supported_com(robot, model, data, com_targ, touching, targ, orient, side_foot)
        com_task = mink.ComTask(cost=np.array([com_cost, com_cost, 0.0]))
        tasks.append(com_task)
    posture = mink.PostureTask(model, cost=posture_cost)
    rest = robot.rest_qpos()
    posture.set_target(rest)
    tasks.append(posture)
    limits = [mink.ConfigurationLimit(model)]

    q = rest.copy()
    q[:3] = targ["pelvis"][0]
    q[3:7] = matrix_to_quat(orient[robot.keypoints["pelvis"]][0])
    cfg.update(q)
    qpos = np.zeros((T, model.nq))
    lo, hi = robot.joint_limits[:, 0], robot.joint_limits[:, 1]
    for t in range(T):
        for task, n, ori, side, pw, ow in updates:
            rot = ori[t] if ori is not None else np.eye(3)
            pos = targ[n][t] if n is not None else np.zeros(3)
            task.set_target(mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rot), pos))
            if side is not None:
                w = foot_w[side][t]
                task.set_position_cost(pw * w)
                if ow:
                    task.set_orientation_cost(ow * w)
        if com_task is not None:
            com_task.set_target(com_targ[t])
        for _ in range(first_iters if t == 0 else iters):
            vel = mink.solve_ik(cfg, tasks, 1.0, solver, damping=1e-3, limits=limits)
            cfg.integrate_inplace(vel, 1.0)
        qt = np.array(cfg.q)
        qt[7:] = np.clip(qt[7:], lo, hi)
        qpos[t] = qt

    # ---------------------------------------------------------------- ground shift
    low, kp_pos = _sole_heights_and_points(robot, model, data, qpos, pts, names)
    stance = contacts.any(axis=1)
    frames = np.arange(T)
    if stance.any():
        shift = np.interp(frames, frames[stance], low[stance])
    else:
        shift = np.full(T, float(low.min()))
    shift = np.minimum(shift, low)
    qpos[:, 2] -= shift
    kp_pos[..., 2] -= shift[:, None]
    err = np.mean([np.linalg.norm(kp_pos[:, i] - targ[n], axis=1).mean() for i, n in enumerate(names)])
    hits = int(np.sum((qpos[:, 7:] <= lo + 1e-3) | (qpos[:, 7:] >= hi - 1e-3)))
    out = robot.qpos_to_motion(qpos, CANONICAL_FPS, name=motion.name)
    meta = dict(motion.meta)
    meta.update(retarget_error_m=float(err), retarget_scale=float(scale), joint_limit_hits=hits,
                retarget_seconds=time.perf_counter() - t0, retarget_robot=robot.name, source_skeleton="smpl")
    return out.replace(meta=meta, extras={"qpos": qpos, "foot_contact": contacts})


def _ankle_pitch(robot, model, data, foot: str) -> tuple[float, np.ndarray]:
    """(torque limit, rest anchor relative to the foot origin) of the foot's pitch hinge.

    The pitch hinge is the nearest hinge on the foot or up its chain whose rest axis is the
    lateral one (world y); ``(inf, 0)`` when there is none.
    """
    import mujoco

    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    fb = b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, foot)
    while b > 0:
        axis = robot.hinge_axes.get(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b))
        if axis is not None and abs(axis[1]) > 0.9:
            j = int(model.body_jntadr[b])
            limit = float(robot.torque_limits[robot.joint_names.index(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j))])
            return limit, np.array(data.xanchor[j]) - np.array(data.xpos[fb])  # mj_kinematics sets xanchor
        b = int(model.body_parentid[b])
    return float("inf"), np.zeros(3)


def _supported_com(robot, model, data, com: np.ndarray, on_floor: np.ndarray, targ: dict, orient: dict,
                   side_foot: dict) -> np.ndarray:
    """The centre-of-mass targets (T, 3) shifted horizontally so that their zero-moment point is supported.

    Per frame with a foot on the floor (``on_floor`` (T, 2), left and right): the support is the
    convex hull of those feet's soles at their targets (position ``targ["<side>_ankle"]``,
    orientation ``orient[foot]``), each sole cut to where its ankle pitch torque carries its share
    of the weight (:data:`ANKLE_TORQUE_SHARE` of ``n * tau / (m g)`` ahead of and behind the
    ankle with ``n`` feet down), shrunk by :data:`COM_MARGIN`. The target's zero-moment point is
    what must lie in it -- not the centre of mass, which a walk carries ahead of the stance foot --
    and where it does not, the whole path is shifted by the cart-table model's solve
    (:func:`physmodpo_core.support.supported_shift`, which also says what is done near flight and at
    the clip's ends): the path starts to move before the point must, so the target does not jump
    when a foot lands.
    """
    import mujoco

    from physmodpo_core.feet import clip_polygon, convex_hull
    from physmodpo_core.support import supported_shift
    from physmodpo_core.types import CANONICAL_FPS

    mg = robot.total_mass * 9.81
    rest, usable = {}, {}  # per side: rest rotation; per (side, feet down): the usable sole (rest frame)
    for s, foot in side_foot.items():
        limit, anchor = _ankle_pitch(robot, model, data, foot)  # leaves data at the rest pose
        rest[s] = np.array(data.xmat[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, foot)]).reshape(3, 3)
        # the sole in the rest frame, which is world-aligned: x forward, y left
        sole = convex_hull((robot.sole_points[foot] @ rest[s].T)[:, :2])
        for n in (1, 2):
            poly = sole
            if np.isfinite(limit):
                reach = ANKLE_TORQUE_SHARE * n * limit / mg
                poly = clip_polygon(poly, np.array([1.0, 0.0]), anchor[0] + reach)
                poly = clip_polygon(poly, np.array([-1.0, 0.0]), reach - anchor[0])
                if not len(poly):
                    poly = anchor[None, :2]
            usable[s, n] = np.c_[poly, np.zeros(len(poly))]
    if len(com) < 3:
        return com.copy()

    def support(t):
        down = [s for k, s in enumerate(("left", "right")) if on_floor[t, k]]
        pts = []
        for s in down:
            turn = orient[side_foot[s]][t] @ rest[s].T  # from the rest frame to the target's
            pts.append(targ[f"{s}_ankle"][t, :2] + (usable[s, len(down)] @ turn.T)[:, :2])
        return np.vstack(pts) if pts else None

    out = com.copy()
    out[:, :2] += supported_shift(com, CANONICAL_FPS, on_floor, support, COM_MARGIN)
    return out


def _sole_heights_and_points(robot, model, data, qpos, pts, names):
    """Lowest sole-point height per frame (T,), and the matched points' world positions (T, K, 3)."""
    import mujoco

    T = qpos.shape[0]
    low = np.zeros(T)
    kp = np.zeros((T, len(names), 3))
    fids = [(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f), robot.sole_points[f]) for f in robot.feet]
    for t in range(T):
        data.qpos[:] = qpos[t]
        mujoco.mj_kinematics(model, data)
        z = np.inf
        for b, sp in fids:
            w = data.xpos[b] + sp @ data.xmat[b].reshape(3, 3).T
            z = min(z, float(w[:, 2].min()))
        low[t] = z
        for i, n in enumerate(names):
            kind, _, idx, _ = pts[n]
            kp[t, i] = data.xpos[idx] if kind == "body" else data.site_xpos[idx]
    return low, kp


# ---------------------------------------------------------------------------- export


def _qpos_of(motion_or_qpos) -> np.ndarray:
    if hasattr(motion_or_qpos, "extras"):
        return np.asarray(motion_or_qpos.extras["qpos"], dtype=np.float64)
    return np.atleast_2d(np.asarray(motion_or_qpos, dtype=np.float64))


def write_csv(path: str, motion_or_qpos) -> int:
    """Write a Unitree-style CSV (no header; ``x y z qx qy qz qw joints...`` per frame); returns the column count."""
    q = _qpos_of(motion_or_qpos)
    quat = q[:, 3:7]
    rows = np.concatenate([q[:, :3], quat[:, 1:4], quat[:, :1], q[:, 7:]], axis=1)
    atomic_write(path, lambda p: np.savetxt(p, rows, delimiter=",", fmt="%.9g"))
    return rows.shape[1]


def read_csv(path: str) -> np.ndarray:
    """Read a CSV written by :func:`write_csv` back as MuJoCo qpos (T, nq) (quaternion w, x, y, z)."""
    rows = np.atleast_2d(np.loadtxt(path, delimiter=","))
    q = np.empty_like(rows)
    q[:, :3] = rows[:, :3]
    q[:, 3] = rows[:, 6]
    q[:, 4:7] = rows[:, 3:6]
    q[:, 7:] = rows[:, 7:]
    return q


def write_npz(path: str, motion_or_qpos, *, fps: float = 30.0, joint_names=()) -> None:
    """Write ``qpos`` (T, nq), ``fps``, ``joint_names``, ``base_pos`` (T, 3), ``base_quat_xyzw`` (T, 4)."""
    q = _qpos_of(motion_or_qpos)
    fps = float(getattr(motion_or_qpos, "fps", fps))

    def save(p):
        with open(p, "wb") as f:
            np.savez(f, qpos=q, fps=np.float64(fps), joint_names=np.array(list(joint_names), dtype=str),
                     base_pos=q[:, :3], base_quat_xyzw=np.concatenate([q[:, 4:7], q[:, 3:4]], axis=1))

    atomic_write(path, save)


def read_npz(path: str) -> dict:
    """Read a file written by :func:`write_npz` (``qpos``, ``fps``, ``joint_names`` ...)."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    out["fps"] = float(out["fps"])
    out["joint_names"] = tuple(str(n) for n in out["joint_names"])
    return out
