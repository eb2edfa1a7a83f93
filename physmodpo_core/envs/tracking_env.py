"""A Gymnasium environment for learning motion imitation: follow a kinematic reference in physics.

Episode
    ``reset`` picks a reference clip and a start time on the control grid (reference state
    initialisation, RSI: uniformly at random from the env's seeded generator, or fixed by
    ``options={"motion": i, "start": k}``) and puts the body in the reference's state there
    (positions and velocities). Each ``step`` holds one action for ``physics_hz // control_hz``
    physics steps. The episode *terminates* on a fall (root more than ``fall_height`` below
    the reference root, or a non-foot body touching the floor where the reference body is
    not near it), on a mean body position error above ``max_body_error``, or on a non-finite
    state; it is *truncated* at the end of the clip.

Reference
    The clip is turned into generalised coordinates by
    :class:`physmodpo_core.tracking.Reference` (angles unwrapped, kept inside the joint
    ranges, lightly smoothed) and sampled on the control grid ``t_k = k / control_hz``;
    reference body positions and orientations come from the embodiment's MuJoCo kinematics of
    those coordinates (equal to the motion's own FK for SMPL), body velocities from backward
    differences on the grid. The simulated body's velocities use the same differences, so
    following the reference exactly gives every term its maximum.

Observation (float32, ``22 + 3 * nu``; 229 for SMPL) — in the *heading frame* (the root's
yaw only, so the policy is invariant to where the body faces):
    root height (1); root orientation with the heading removed, 6D (two matrix columns, 6);
    root linear velocity (3) and angular velocity (3), heading frame; joint positions (nu)
    and velocities (nu); the reference at the next control step: joint positions (nu), root
    position relative to the current root (3, heading frame) and root orientation relative to
    the heading (6D, 6).

Action (float32 in [-1, 1]^nu)
    ``"pd_targets"``: joint targets ``q_ref(next) + action_scale * a``, clipped to the joint
    ranges, followed by a joint PD (the embodiment's ``pd_gains`` times ``pd_scale``) evaluated
    at every physics step, torques clipped to the torque limits. ``"torque"``: torques
    ``a * torque_limits``. Both simulators apply the torques themselves (MuJoCo motors of gear
    1; PyBullet ``TORQUE_CONTROL`` with the default velocity motors switched off).

Reward (in [0, 1]; PHC / DeepMimic style), with per-body means over the skeleton's joints:
    ``0.5 exp(-100 dpos) + 0.3 exp(-10 drot) + 0.1 exp(-0.1 dv) + 0.1 exp(-0.1 dw)``, where
    ``dpos`` is the mean squared body position error (m^2), ``drot`` the mean squared body
    rotation angle error (rad^2), ``dv`` / ``dw`` the mean squared body linear (m^2/s^2) and
    angular (rad^2/s^2) velocity errors. Weights and scales are constructor arguments; the
    terms are in ``info["reward_terms"]``.

``info``: ``body_error`` (mean body position error, m), ``motion`` (clip name), ``step``
(control step on the clip), ``time`` (s), ``reward_terms``, and ``termination`` (the reason,
empty while running).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

__all__ = ["TrackingEnv", "imitation_reward", "PHC_WEIGHTS", "PHC_SCALES", "SIMULATORS", "ACTION_MODES"]

SIMULATORS = ("mujoco", "pybullet")
ACTION_MODES = ("pd_targets", "torque")
#: weights of the position, rotation, linear and angular velocity terms
PHC_WEIGHTS = (0.5, 0.3, 0.1, 0.1)
#: observations are clipped to +-this (a diverging state terminates long before)
OBS_BOUND = 1e4
#: the matching exponential scales
PHC_SCALES = (100.0, 10.0, 0.1, 0.1)


def _rotation_angle(r: np.ndarray) -> np.ndarray:
    """Angle (radians) of rotation matrices (..., 3, 3)."""
    c = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def _rotation_log(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3)."""
    from physmodpo_core.rotations import matrix_to_quat, quat_to_axis_angle

    return quat_to_axis_angle(matrix_to_quat(r))


def imitation_reward(pos: np.ndarray, rot: np.ndarray, vel: np.ndarray, angvel: np.ndarray,
                     ref_pos: np.ndarray, ref_rot: np.ndarray, ref_vel: np.ndarray, ref_angvel: np.ndarray,
                     weights: Sequence[float] = PHC_WEIGHTS, scales: Sequence[float] = PHC_SCALES
                     ) -> tuple[float, dict[str, float]]:
    """The imitation reward of one state (see the module docstring) and its terms.

    Args: body positions (J, 3), world rotations (J, 3, 3), linear (J, 3) and angular (J, 3)
    velocities of the simulated body and of the reference. Returns ``(reward, terms)``;
    ``reward`` lies in ``[0, sum(weights)]`` and is maximal when the two states are equal.
    """
    dpos = float(np.mean(np.sum((np.asarray(pos) - ref_pos) ** 2, axis=-1)))
    rel = np.swapaxes(np.asarray(ref_rot), -1, -2) @ np.asarray(rot)
    drot = float(np.mean(_rotation_angle(rel) ** 2))
    dv = float(np.mean(np.sum((np.asarray(vel) - ref_vel) ** 2, axis=-1)))
    dw = float(np.mean(np.sum((np.asarray(angvel) - ref_angvel) ** 2, axis=-1)))
    errs = (dpos, drot, dv, dw)
    parts = [float(w * np.exp(-s * e)) for w, s, e in zip(weights, scales, errs)]
    terms = {"pos": parts[0], "rot": parts[1], "vel": parts[2], "angvel": parts[3],
             "dpos": dpos, "drot": drot, "dv": dv, "dw": dw}
    return float(sum(parts)), terms


def _heading(rot: np.ndarray) -> np.ndarray:
    """The yaw-only rotation (3, 3) of a root orientation."""
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _six_d(r: np.ndarray) -> np.ndarray:
    return r[:, :2].T.reshape(-1)


class _Clip:
    """One reference clip sampled on the control grid."""

    def __init__(self, env: "TrackingEnv", motion):
        from physmodpo_core.tracking import Reference

        self.name = motion.name
        ref = Reference(env.embodiment, env.mj_model, motion, smooth_s=env.smooth_s)
        dt = env.dt
        self.n_steps = int(np.floor(ref.duration / dt + 1e-9))  # the last grid index
        qs, vs = [], []
        for k in range(self.n_steps + 1):
            q, v, _ = ref.at(k * dt)
            qs.append(q)
            vs.append(v)
        self.qpos, self.qvel = np.array(qs), np.array(vs)
        pos, rot = zip(*(env.kinematics(q) for q in self.qpos))
        self.pos, self.rot = np.array(pos), np.array(rot)
        self.vel = np.zeros_like(self.pos)
        self.angvel = np.zeros_like(self.pos)
        if self.n_steps > 0:
            self.vel[1:] = (self.pos[1:] - self.pos[:-1]) / dt
            rel = self.rot[1:] @ np.swapaxes(self.rot[:-1], -1, -2)
            self.angvel[1:] = _rotation_log(rel) / dt
            self.vel[0], self.angvel[0] = self.vel[1], self.angvel[1]


class TrackingEnv(gym.Env):
    """Imitation of kinematic references in MuJoCo or PyBullet (see the module docstring).

    Args:
        embodiment: a registry name (``"smpl"``, ``"unitree-g1"`` ...) or an embodiment object.
        simulator: ``"mujoco"`` or ``"pybullet"``.
        motions: reference motions (a list of :class:`~physmodpo_core.types.Motion`, or a
            path to a motion dataset ``.npz``); default: the first ``n_default_motions`` clips
            (by name) of the embedded test split. Motions on the SMPL skeleton are retargeted
            to the embodiment. Clips are cut to ``max_frames`` frames when given.
        action_mode: ``"pd_targets"`` or ``"torque"``.
        control_hz: policy rate (30 to 60); ``physics_hz`` must be a multiple of it.
        embodiment_params: raw params for the registry when ``embodiment`` is a name.
        action_scale: radians per unit action around the reference (``pd_targets``).
        pd_scale: multiplies the embodiment's ``pd_gains``.
        max_body_error: metres; a larger mean body error terminates the episode.
        fall_height: metres the root may sink below the reference root.
        ground_clearance: a non-foot body may touch the floor where the reference body is
            lower than this (m): rolls, crawls, get-ups.
        reward_weights, reward_scales: the four terms of :func:`imitation_reward`.
        render_mode: ``None`` or ``"rgb_array"`` (MuJoCo offscreen, ``MUJOCO_GL=egl``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, embodiment: Any = "smpl", simulator: str = "mujoco", motions: Any = None,
                 action_mode: str = "pd_targets", control_hz: int = 30, physics_hz: int = 480,
                 embodiment_params: dict | None = None, action_scale: float = 0.5, pd_scale: float = 1.0,
                 max_body_error: float = 0.5, fall_height: float = 0.4, ground_clearance: float = 0.15,
                 reward_weights: Sequence[float] = PHC_WEIGHTS, reward_scales: Sequence[float] = PHC_SCALES,
                 n_default_motions: int = 4, max_frames: int | None = None, smooth_s: float = 0.04,
                 render_mode: str | None = None, width: int = 320, height: int = 240):
        os.environ.setdefault("MUJOCO_GL", "egl")  # read when mujoco is first imported
        import mujoco

        if simulator not in SIMULATORS:
            raise ValueError(f"unknown simulator {simulator!r}; choose one of {', '.join(SIMULATORS)}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action mode {action_mode!r}; choose one of {', '.join(ACTION_MODES)}")
        if not 30 <= int(control_hz) <= 60:
            raise ValueError(f"control_hz must be between 30 and 60, got {control_hz}")
        if int(physics_hz) <= 0 or int(physics_hz) % int(control_hz):
            raise ValueError(f"physics_hz ({physics_hz}) must be a positive multiple of control_hz ({control_hz})")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unsupported render mode {render_mode!r}")
        if len(reward_weights) != 4 or len(reward_scales) != 4:
            raise ValueError("reward_weights and reward_scales need four entries (pos, rot, vel, angvel)")
        self.simulator, self.action_mode = simulator, action_mode
        self.control_hz, self.physics_hz = int(control_hz), int(physics_hz)
        self.dt = 1.0 / self.control_hz
        self.n_sub = self.physics_hz // self.control_hz
        self.action_scale, self.max_body_error = float(action_scale), float(max_body_error)
        self.fall_height, self.ground_clearance = float(fall_height), float(ground_clearance)
        self.reward_weights, self.reward_scales = tuple(reward_weights), tuple(reward_scales)
        self.smooth_s = float(smooth_s)
        self.render_mode, self.width, self.height = render_mode, int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": self.control_hz}

        if isinstance(embodiment, str):
            from physmodpo_core.registry import get_registry

            embodiment = get_registry().create("embodiment", embodiment, dict(embodiment_params or {}))
        self.embodiment = emb = embodiment
        self.mj_model = mujoco.MjModel.from_xml_string(emb.mjcf())
        self.mj_model.opt.timestep = 1.0 / self.physics_hz
        self._kin = mujoco.MjData(self.mj_model)
        body_of = getattr(emb, "body_of_joint", {}) or {}
        self.body_names = tuple(body_of.get(n, n) for n in emb.skeleton.joint_names)
        self.body_ids = np.array([mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, b)
                                  for b in self.body_names])
        if np.any(self.body_ids < 0):
            missing = [b for b, i in zip(self.body_names, self.body_ids) if i < 0]
            raise ValueError(f"embodiment {emb.name!r}: the MuJoCo model has no body {missing[0]!r}")
        self.foot_bodies = set(emb.feet)
        self.nu = len(emb.joint_names)
        self.torque_limits = np.asarray(emb.torque_limits, dtype=np.float64)
        self.joint_limits = np.asarray(emb.joint_limits, dtype=np.float64)
        kp, kd = emb.pd_gains
        self.kp, self.kd = self._stable_gains(pd_scale * np.asarray(kp, dtype=np.float64),
                                              pd_scale * np.asarray(kd, dtype=np.float64))

        self.clips = [_Clip(self, m) for m in self._load_motions(motions, n_default_motions, max_frames)]
        self.clips = [c for c in self.clips if c.n_steps >= 1]
        if not self.clips:
            raise ValueError("no reference clip is long enough for one control step")

        n_obs = 22 + 3 * self.nu
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(n_obs,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.nu,), dtype=np.float32)

        self._backend = _MujocoBackend(self) if simulator == "mujoco" else _PyBulletBackend(self)
        self._renderer = None
        self._clip: _Clip = self.clips[0]
        self._k = 0
        self._prev_pos = self._clip.pos[0]
        self._prev_rot = self._clip.rot[0]
        self._qpos, self._qvel = self._clip.qpos[0], self._clip.qvel[0]

    # ------------------------------------------------------------------ set-up
    def _load_motions(self, motions, n_default: int, max_frames: int | None) -> list:
        from physmodpo_core.skeleton import smpl_skeleton

        if motions is None:
            from physmodpo_core.data.dataset import load_default

            motions = sorted(load_default(split="test"), key=lambda m: m.name)[:n_default]
        elif isinstance(motions, (str, Path)):
            from physmodpo_core.data.dataset import load_motions

            motions = load_motions(motions)
        motions = list(motions)
        if not motions:
            raise ValueError("no reference motions")
        out = []
        emb_sk = self.embodiment.skeleton
        for m in motions:
            if not m.skeleton.same_as(emb_sk) and m.skeleton.same_as(smpl_skeleton()):
                m = self.embodiment.retarget(m)
            if max_frames is not None:
                m = m.slice(0, int(max_frames))
            out.append(m)
        return out

    def _stable_gains(self, kp: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """PD gains capped where the explicit per-physics-step PD would be unstable.

        ``I`` is each joint's articulated inertia in the rest pose, ``1 / diag(M^-1)`` of the
        joint-space inertia ``M`` (without MuJoCo's armature in PyBullet, which has none): the
        inertia a joint torque meets when every other joint is free. Gains are capped at
        ``kd <= 0.3 I / dt`` and ``kp <= 0.05 I / dt^2``, so light distal joints and the
        1 g intermediate links of PyBullet's three-hinge joints get softer gains.
        """
        import mujoco

        m = mujoco.MjModel.from_xml_string(self.embodiment.mjcf())
        if self.simulator == "pybullet":
            m.dof_armature[:] = 0.0
        d = mujoco.MjData(m)
        rest = getattr(self.embodiment, "rest_qpos", None)
        if rest is not None:
            d.qpos[:] = rest()
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        try:
            mujoco.mj_fullM(m, full, d.qM)
        except (TypeError, AttributeError):  # newer MuJoCo takes the data
            mujoco.mj_fullM(m, d, full)
        inertia = 1.0 / np.diag(np.linalg.inv(full))[6:]
        inertia = np.maximum(inertia, 1e-9)
        h = 1.0 / self.physics_hz
        return np.minimum(kp, 0.05 * inertia / h ** 2), np.minimum(kd, 0.3 * inertia / h)

    def kinematics(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Body positions (J, 3) and world rotations (J, 3, 3), skeleton order, of MuJoCo ``qpos``."""
        import mujoco

        self._kin.qpos[:] = qpos
        mujoco.mj_kinematics(self.mj_model, self._kin)
        ids = self.body_ids
        return self._kin.xpos[ids].copy(), self._kin.xmat[ids].reshape(-1, 3, 3).copy()

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        i = options.get("motion")
        i = int(self.np_random.integers(len(self.clips))) if i is None else int(i)
        if not 0 <= i < len(self.clips):
            raise ValueError(f"motion index {i} out of range (0..{len(self.clips) - 1})")
        clip = self.clips[i]
        k = options.get("start")
        k = int(self.np_random.integers(clip.n_steps)) if k is None else int(k)
        if not 0 <= k < clip.n_steps:
            raise ValueError(f"start step {k} out of range (0..{clip.n_steps - 1})")
        self._clip, self._k = clip, k
        self._backend.reset(clip.qpos[k], clip.qvel[k])
        self._qpos, self._qvel = self._backend.state()
        self._prev_pos, self._prev_rot = self.kinematics(self._qpos)
        err = float(np.linalg.norm(self._prev_pos - clip.pos[k], axis=-1).mean())
        return self._observation(), self._info(err, {}, "")

    def step(self, action):
        clip, k = self._clip, self._k
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.nu), -1.0, 1.0)
        if self.action_mode == "torque":
            tau = a * self.torque_limits
            self._backend.run(lambda q, v: tau)
        else:
            target = np.clip(clip.qpos[k + 1, 7:] + self.action_scale * a, self.joint_limits[:, 0],
                             self.joint_limits[:, 1])

            def pd(q, v):
                return np.clip(self.kp * (target - q[7:]) - self.kd * v[6:], -self.torque_limits, self.torque_limits)

            self._backend.run(pd)
        k += 1
        self._k = k
        qpos, qvel = self._backend.state()
        reason = ""
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))) or np.abs(qvel).max() > 1e3:
            reason = "nan"
            qpos, qvel = self._qpos, self._qvel  # keep the last good state for the observation
        self._qpos, self._qvel = qpos, qvel
        pos, rot = self.kinematics(qpos)
        vel = (pos - self._prev_pos) / self.dt
        angvel = _rotation_log(rot @ np.swapaxes(self._prev_rot, -1, -2)) / self.dt
        self._prev_pos, self._prev_rot = pos, rot
        if reason:
            reward, terms = 0.0, {}
            err = float("nan")
        else:
            reward, terms = imitation_reward(pos, rot, vel, angvel, clip.pos[k], clip.rot[k], clip.vel[k],
                                             clip.angvel[k], self.reward_weights, self.reward_scales)
            err = float(np.linalg.norm(pos - clip.pos[k], axis=-1).mean())
            reason = self._failure(qpos, err, k)
        terminated = bool(reason)
        truncated = not terminated and k >= clip.n_steps
        return self._observation(), float(reward), terminated, truncated, self._info(err, terms, reason)

    def _failure(self, qpos, err: float, k: int) -> str:
        clip = self._clip
        if qpos[2] < clip.qpos[k, 2] - self.fall_height:
            return "fall: root height"
        for j in self._backend.floor_contacts():
            name = self.body_names[j]
            if name in self.foot_bodies:
                continue
            if clip.pos[k, j, 2] > self.ground_clearance + 0.1:
                return f"fall: {name} touched the floor"
        if err > self.max_body_error:
            return "tracking_error"
        return ""

    def _observation(self) -> np.ndarray:
        from physmodpo_core.rotations import quat_to_matrix

        q, v = self._qpos, self._qvel
        clip = self._clip
        nxt = min(self._k + 1, clip.n_steps)
        r = quat_to_matrix(q[3:7])
        h = _heading(r)
        ht = h.T
        ref_q = clip.qpos[nxt]
        obs = np.concatenate([
            [q[2]], _six_d(ht @ r), ht @ v[:3], ht @ (r @ v[3:6]), q[7:], v[6:],
            ref_q[7:], ht @ (ref_q[:3] - q[:3]), _six_d(ht @ quat_to_matrix(ref_q[3:7])),
        ])
        return np.clip(obs, -OBS_BOUND, OBS_BOUND).astype(np.float32)

    def _info(self, err: float, terms: dict, reason: str) -> dict:
        return {"body_error": err, "motion": self._clip.name, "step": self._k, "time": self._k * self.dt,
                "reward_terms": terms, "termination": reason}

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        import mujoco

        os.environ.setdefault("MUJOCO_GL", "egl")
        if self._renderer is None:
            self._render_data = mujoco.MjData(self.mj_model)
            self._renderer = mujoco.Renderer(self.mj_model, self.height, self.width)
            self._camera = mujoco.MjvCamera()
            self._camera.distance, self._camera.elevation, self._camera.azimuth = 3.0, -15.0, 90.0
        self._render_data.qpos[:] = self._qpos
        mujoco.mj_kinematics(self.mj_model, self._render_data)
        self._camera.lookat[:] = [self._qpos[0], self._qpos[1], 0.9]
        self._renderer.update_scene(self._render_data, camera=self._camera)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        backend = getattr(self, "_backend", None)
        if backend is not None:
            backend.close()
            self._backend = None


# ---------------------------------------------------------------------------------------- simulators
class _MujocoBackend:
    def __init__(self, env: TrackingEnv):
        import mujoco

        self.mj, self.env = mujoco, env
        self.model = mujoco.MjModel.from_xml_string(env.embodiment.mjcf())
        self.model.opt.timestep = 1.0 / env.physics_hz
        self.data = mujoco.MjData(self.model)
        m = self.model
        if m.nu != env.nu:
            raise ValueError(f"embodiment {env.embodiment.name!r}: {m.nu} actuators for {env.nu} joints")
        gear = m.actuator_gear[:, 0].copy()
        self.inv_gear = 1.0 / np.where(gear == 0, 1.0, gear)
        self.floor_geoms = np.array([m.geom_bodyid[g] == 0 for g in range(m.ngeom)])
        self.joint_of_body = {int(b): j for j, b in enumerate(env.body_ids)}

    def reset(self, qpos, qvel):
        self.mj.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        self.mj.mj_forward(self.model, self.data)

    def run(self, torque_fn):
        d = self.data
        for _ in range(self.env.n_sub):
            d.ctrl[:] = torque_fn(d.qpos, d.qvel) * self.inv_gear
            self.mj.mj_step(self.model, d)
        self.mj.mj_forward(self.model, d)  # contacts of the final state

    def state(self):
        return self.data.qpos.copy(), self.data.qvel.copy()

    def floor_contacts(self) -> list[int]:
        d, m = self.data, self.model
        out = []
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            if self.floor_geoms[g1] == self.floor_geoms[g2]:
                continue
            other = g2 if self.floor_geoms[g1] else g1
            j = self.joint_of_body.get(int(m.geom_bodyid[other]))
            if j is not None:
                out.append(j)
        return out

    def close(self):
        pass


#: how far a PyBullet body is lifted at a reset to drop its cached floor contacts, m
LIFT_CLEAR_M = 10.0


class _PyBulletBackend:
    def __init__(self, env: TrackingEnv):
        import pybullet as p

        self.p, self.env = p, env
        emb = env.embodiment
        for attr in ("load_pybullet", "pybullet_set_qpos", "pybullet_get_state", "pybullet_joint_indices",
                     "pybullet_link_indices", "pybullet_floor"):
            if not hasattr(emb, attr):
                raise ValueError(f"embodiment {emb.name!r} has no PyBullet support ({attr})")
        self.client = p.connect(p.DIRECT)
        try:
            self.body = emb.load_pybullet(self.client)
            p.setGravity(0, 0, -9.81, physicsClientId=self.client)
            p.setPhysicsEngineParameter(fixedTimeStep=1.0 / env.physics_hz, numSubSteps=0,
                                        deterministicOverlappingPairs=1, physicsClientId=self.client)
            self.joints = list(emb.pybullet_joint_indices(self.client, self.body))
            # every movable joint's default velocity motor off: torques alone move the body
            movable = [j for j in range(p.getNumJoints(self.body, physicsClientId=self.client))
                       if p.getJointInfo(self.body, j, physicsClientId=self.client)[2] != p.JOINT_FIXED]
            p.setJointMotorControlArray(self.body, movable, p.VELOCITY_CONTROL, forces=[0.0] * len(movable),
                                        physicsClientId=self.client)
            self.floor = emb.pybullet_floor(self.client, self.body)
            links = emb.pybullet_link_indices(self.client, self.body)
            self.joint_of_link = {links[b]: j for j, b in enumerate(env.body_names) if b in links}
            self.snapshot = p.saveState(physicsClientId=self.client)
        except BaseException:
            p.disconnect(physicsClientId=self.client)
            raise

    def reset(self, qpos, qvel):
        # Equal resets must give equal episodes, but restoring the snapshot keeps the floor contacts
        # the last episode left in PyBullet's caches (on the G1 a first step after them differed by
        # up to 7 in a joint velocity): lifted 10 m clear and collided once, the body has none left
        p, c = self.p, self.client
        pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
        p.resetBasePositionAndOrientation(self.body, [pos[0], pos[1], pos[2] + LIFT_CLEAR_M], orn, physicsClientId=c)
        p.performCollisionDetection(physicsClientId=c)
        p.restoreState(stateId=self.snapshot, physicsClientId=c)
        self.env.embodiment.pybullet_set_qpos(c, self.body, qpos, qvel)

    def run(self, torque_fn):
        p, c = self.p, self.client
        emb = self.env.embodiment
        for _ in range(self.env.n_sub):
            q, v = emb.pybullet_get_state(c, self.body)
            tau = torque_fn(q, v)
            p.setJointMotorControlArray(self.body, self.joints, p.TORQUE_CONTROL, forces=tau.tolist(),
                                        physicsClientId=c)
            p.stepSimulation(physicsClientId=c)

    def state(self):
        return self.env.embodiment.pybullet_get_state(self.client, self.body)

    def floor_contacts(self) -> list[int]:
        if self.floor < 0:
            return []
        pts = self.p.getContactPoints(bodyA=self.body, bodyB=self.floor, physicsClientId=self.client)
        out = []
        for pt in pts:
            j = self.joint_of_link.get(int(pt[3]))
            if j is not None:
                out.append(j)
        return out

    def close(self):
        if self.client is not None:
            try:
                self.p.disconnect(physicsClientId=self.client)
            except Exception:  # already gone
                pass
            self.client = None
