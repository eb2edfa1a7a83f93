"""``mujoco-wbc`` and ``mujoco-hover``: whole-body tracking in MuJoCo, no training needed.

The body is moved by joint torques only, within the embodiment's torque limits (the
actuators' force range); contacts and friction come from MuJoCo. The controller is
:class:`~physmodpo_plugins.trackers._wbc.WholeBodyController`; reference state
initialisation from the first frame; the control and physics rates are params.

Status (work in progress, issue 3): static and slow clips (bow, wave, raise hands, bye)
track to about 1 cm. Reactively (the default), walking and running fail within 1-3 s: the
body drifts from the reference (sideways over its stance foot, or behind it) and no single
control step can bring it back. With ``lookahead_samples`` > 0 the tracker plans: every
``lookahead_every`` seconds it rolls candidate target shifts forward in a copy of the
simulation and keeps the one that stays closest to the reference (:class:`_Lookahead`);
that holds most walking clips, at a cost of tens of rollouts per second of motion. See
``benchmarks/quick_eval.py`` for the per-content table.
The contacts are the sole corners the reference has down on feet that touch the floor
(so a foot landing on an edge is turned flat rather than leaving a one-point support), and
contact forces and accelerations are chosen together in one QP.
With ``support_shift`` the root and centre-of-mass targets are first moved, over the whole clip
at once, so that the reference's zero-moment point stays over the sole corners it has down (the
cart-table solve of :mod:`physmodpo_core.support`, which the retargeting applies to the robots'
centre of mass): a capture's lean or sway past its feet, which no torque-only body can follow
frame by frame, is taken back over them ahead of time. The body starts from the shifted first
frame; the errors are still measured against the reference itself.

``mujoco-hover`` is the masked mode (the HOVER / MaskedMimic role): it follows only the
controlled targets of the condition (joint positions at given frames) with Cartesian tasks
and otherwise keeps its balance, holding the reference's posture loosely.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass

import numpy as np

from physmodpo_core import hookimpl

__all__ = ["WBCParams", "MujocoWBC", "prepare_model", "reference_wrench_residual"]

#: masked mode: controlled frames at most this far apart are joined by a moving target, s
TARGET_BRIDGE_S = 0.34


@dataclass(frozen=True)
class WBCParams:
    """Params of the whole-body trackers (MuJoCo and PyBullet share them)."""

    physics_hz: int = 480  #: simulation rate
    control_hz: int = 60  #: controller rate; physics_hz must be a multiple of it
    smooth_s: float = 0.03  #: reference smoothing (std) of the tracked positions, seconds
    smooth_edge: str = "linear"  #: ... its padding at the clip ends: "linear" (unbiased for a moving body) or "replicate"
    root_freq: float = 8.0  #: root feedback natural frequency, rad/s
    joint_freq: float = 12.0
    foot_freq: float = 15.0  #: swing-foot task (was 10 while the swinging legs' joints kept their full weight)
    # (15, MuJoCo's foot_freq, is the gain the targets had there while every Cartesian task took the
    # feet's; with the targets moving between their controlled frames, on 6 test clips with the
    # pelvis and the left wrist controlled on 25% of the frames, 15 followed them to 1.8 cm in
    # MuJoCo (8: 3.2) and 1.5 in PyBullet (10, its foot_freq: 2.1), with as many clips held)
    target_freq: float = 15.0  #: masked mode: controlled-target feedback natural frequency, rad/s
    w_root: float = 10.0
    w_joint: float = 1.0
    w_foot: float = 30.0
    w_target: float = 30.0
    swing_joint_weight: float = 0.1  #: joint tracking of a swinging leg, relative to w_joint: its foot task leads (1 = like every joint)
    swing_lift: float = 0.03  #: a swinging foot that touches the floor gets its target raised until its lowest sole corner is this high, m (0 = off)
    w_foot_orientation: float = 0.0  #: planted feet turn towards the reference foot orientation (0 = off)
    mu: float = 0.7  #: friction coefficient the controller plans with (the floor's is higher)
    ll_stiffness: float = 1.0  #: low-level joint PD stiffness, in torque limits per radian
    ll_damping: float = 0.1  #: low-level joint PD damping, seconds (kd = ll_damping * kp)
    contact_height: float = 0.035  #: reference foot planted below this sole height, m
    contact_speed: float = 0.6  #: ... and slower than this, m/s
    landing_height: float = 0.0  #: ... or below this sole height (0 = off), m
    landing_speed: float = 4.0  #: ... and slower than this, m/s (a foot landing or pushing off; was 2.5 before flight_landing_height)
    flight_landing_height: float = 0.02  #: ... or, on frames where no foot is planted otherwise, below this sole height and slower than landing_speed (0 = off), m
    release_height: float = 0.012  #: ... and, on the cleaned floor, its sole lower than this, m (0 = off)
    contacts_from_reference: bool = True  #: push only on feet the reference has planted (else on any touching foot)
    sole_contacts: bool = True  #: push on the sole corners the reference has down (else on MuJoCo's contact points)
    sole_tolerance: float = 0.015  #: a planted foot's sole corner is down when within this of its lowest corner, m
    touch_distance: float = 0.01  #: a foot counts as touching when a sole corner is this close to the floor, m
    swing_clearance: float = 0.005  #: swing-foot targets keep their soles this far above the floor, m (0 = as captured)
    max_error: float = 0.5  #: episode ends when the mean body error exceeds this, m
    balance: bool = True  #: contact forces from the centre-of-mass balance law (else from the root PD)
    com_smooth_frames: float = 2.0  #: smoothing (std, frames) of the reference's centre of mass and angular momentum
    com_freq: float = 6.0  #: centre-of-mass feedback natural frequency, rad/s
    joint_qp: bool = True  #: contact forces and accelerations in one QP (else forces first from the balance law)
    w_com: float = 100.0  #: joint QP: weight of the centre-of-mass acceleration task
    w_angmom: float = 0.0  #: joint QP: weight of the angular-momentum rate task (0 = off)
    cop_margin: float = 0.01  #: centre of pressure kept this far inside the support polygon, m (only with joint_qp off: the joint QP keeps it inside by its corner forces, without a margin)
    torque_limit_passes: int = 3  #: joint QP: re-solves with penalties on torques beyond their limits (0 = clip only)
    w_torque_limit: float = 1e5  #: ... weight of those penalties (per squared fraction of the limit)
    step_gain: float = 1.0  #: capture-point stepping (0 = off): swing-foot shift per metre of CoM error (reactively 1 holds 3 to 4 more of SMPL's and the G1's test clips than 0)
    max_step_offset: float = 0.25  #: bound on that shift, m
    lookahead_samples: int = 0  #: predictive sampling: candidate plans tried per replanning (0 = off, reactive only)
    # (1.2 s: SMPL, G1 and H1 hold 0.95, 0.91 and 0.80 of the test clips; before the swing legs were
    # weighted down, stepping was on and flight landings were planted 0.89, 0.84 and 0.73, and at 0.8 s
    # 0.82, 0.77, 0.52)
    lookahead_horizon: float = 1.2  #: ... each rolled out this many seconds in a copy of the simulation
    lookahead_every: float = 0.05  #: ... replanning period, s
    lookahead_sigma: float = 0.06  #: ... standard deviation of the sampled target shifts, m
    lookahead_tolerance: float = 0.05  #: ... keep the previous plan unsampled while its rollout costs less, m
    lookahead_drift: float = 0.0  #: ... or less than the body's present error plus this, m (0 = off)
    lookahead_accept: float = 0.0  #: ... stop sampling once a candidate's rollout costs less than this, m (0 = try them all)
    lookahead_reuse: float = 0.0  #: ... no new rollout while the kept plan's rollout predicts that for this long, s (0 = off)
    # (with 8 samples, on the 44 test clips: at 360 Hz SMPL holds what it holds at the plant's 480 Hz,
    # 43 and 42 clips at seeds 0 and 1, in two thirds of the time, but the G1 holds 41, 38 and 39
    # at seeds 0 to 2 against 40 at each, its runs less often; 240 Hz lost SMPL a run and both
    # dashes at seed 1, 120 Hz two runs and a dash at seed 0. That was before continued rollouts,
    # which need the plant's rate: with them 480 Hz is the faster, 151 s against 179 s at 360)
    lookahead_physics_hz: int = 0  #: ... the rollouts' physics rate, Hz, as a whole number of steps per control step, at most physics_hz (0 = physics_hz)
    lookahead_continue: float = 1e-6  #: ... the kept plan's rollout is continued, not rolled out anew, while the state it predicted matches the body's to this (m and rad, velocities times the control interval; 0 = off)
    pb_motor_share: float = 0.05  #: PyBullet: share of each torque limit for a velocity motor holding the predicted joint velocity between control steps (0 = torque only)
    # (PyBullet's own default. Reactively on the 44 test clips SMPL held 25 at 6.4 cm with 10 iterations
    # (which once held as many clips as 50 at less cost), 29 at 5.3 cm with 25 and 30 at 4.8 cm with 50,
    # in 1.3 times the time of 10; the G1 24 with 10 and 50, the H1 21 and 20, at the same speed)
    pb_solver_iterations: int = 50  #: PyBullet: constraint solver iterations per step
    # (support_shift on the 44 test clips, off -> on: reactively SMPL 31 -> 33, G1 22 -> 25, H1 19 -> 20,
    # pybullet-wbc 20 -> 20; with lookahead at seeds 0 / 1 SMPL 43 / 42 -> 43 / 42 (DeepMimic's 7: 4 / 4 -> 5 / 5),
    # H1 (8 samples) 37 / 38 -> 39 / 39, G1 (12 samples) 42 / 41 -> 41 / 42; the shift needs ``balance``)
    support_shift: bool = True  #: the root and centre-of-mass targets shifted (cart-table model) to keep the reference's zero-moment point over its planted soles
    support_margin: float = 0.02  #: ... this far inside them, m (reactively on SMPL's test clips 0.02 held 33, 0.01 and 0.03 held 32)
    masked: bool = False  #: follow only the condition's controlled targets
    posture_weight: float = 0.1  #: masked mode: weight of the reference posture relative to w_joint

    def __post_init__(self):
        if self.physics_hz <= 0 or self.control_hz <= 0 or self.physics_hz % self.control_hz:
            raise ValueError("physics_hz must be a positive multiple of control_hz")
        if self.max_error <= 0 or self.mu <= 0:
            raise ValueError("max_error and mu must be positive")
        if self.swing_clearance < 0 or self.swing_lift < 0:
            raise ValueError("swing_clearance and swing_lift must be >= 0")
        if not 0.0 < self.swing_joint_weight <= 1.0:
            raise ValueError("swing_joint_weight must be in (0, 1]")
        if not 0.0 <= self.pb_motor_share < 1.0 or self.pb_solver_iterations < 1:
            raise ValueError("pb_motor_share must be in [0, 1) and pb_solver_iterations >= 1")
        from physmodpo_core.tracking import SMOOTH_EDGES

        if self.smooth_edge not in SMOOTH_EDGES:
            raise ValueError(f"smooth_edge must be one of {SMOOTH_EDGES}, got {self.smooth_edge!r}")
        if self.lookahead_samples < 0 or self.lookahead_horizon <= 0 or self.lookahead_every <= 0:
            raise ValueError("lookahead_samples must be >= 0, lookahead_horizon and lookahead_every positive")
        if self.lookahead_physics_hz < 0:
            raise ValueError(f"lookahead_physics_hz must be >= 0 (0 = physics_hz), got {self.lookahead_physics_hz}")
        if not (self.lookahead_accept >= 0 and self.lookahead_drift >= 0):
            raise ValueError("lookahead_accept and lookahead_drift must be >= 0 (0 = off), "
                             f"got {self.lookahead_accept} and {self.lookahead_drift}")
        if not self.lookahead_continue >= 0:
            raise ValueError(f"lookahead_continue must be >= 0 (0 = off), got {self.lookahead_continue}")
        if not self.support_margin >= 0:
            raise ValueError(f"support_margin must be >= 0, got {self.support_margin}")

    @property
    def rollout_substeps(self) -> int:
        """Physics steps per control step in the lookahead's rollouts: ``lookahead_physics_hz`` rounded
        to a whole number of them, at least one and at most the plant's (``physics_hz / control_hz``)."""
        full = self.physics_hz // self.control_hz
        if self.lookahead_physics_hz <= 0:
            return full
        return min(max(int(round(self.lookahead_physics_hz / self.control_hz)), 1), full)


def prepare_model(embodiment, params: WBCParams):
    """The embodiment's MuJoCo model at the tracker's physics rate, actuators as torque-limited joint PD.

    Each actuator becomes ``force = kp * ctrl - kp * q - kd * qdot`` clamped to the embodiment's
    torque limit, integrated implicitly by MuJoCo; the controller writes ``ctrl`` so that the
    force equals its torque plus a correction towards its predicted trajectory.
    """
    import mujoco

    model = mujoco.MjModel.from_xml_string(embodiment.mjcf())
    model.opt.timestep = 1.0 / params.physics_hz
    tau = np.asarray(embodiment.torque_limits, dtype=np.float64)
    kp = params.ll_stiffness * tau
    kd = params.ll_damping * kp
    model.actuator_gaintype[:] = int(mujoco.mjtGain.mjGAIN_FIXED)
    model.actuator_biastype[:] = int(mujoco.mjtBias.mjBIAS_AFFINE)
    model.actuator_gainprm[:] = 0.0
    model.actuator_biasprm[:] = 0.0
    model.actuator_gainprm[:, 0] = kp
    model.actuator_biasprm[:, 1] = -kp
    model.actuator_biasprm[:, 2] = -kd
    model.actuator_gear[:] = 0.0
    model.actuator_gear[:, 0] = 1.0
    model.actuator_ctrllimited[:] = 0
    model.actuator_forcelimited[:] = 1
    model.actuator_forcerange[:, 0] = -tau
    model.actuator_forcerange[:, 1] = tau
    return model, kp, kd


_THREADPOOLS: list = []  # threadpoolctl's view of the loaded BLAS/OpenMP libraries, found once per process


def _one_blas_thread():
    """A context limiting BLAS/OpenMP to one thread (threadpoolctl), or a no-op without it.

    The libraries are looked up once per process (a scan of the loaded shared objects, about 3 ms:
    a tenth of a short clip's tracking time when done per call)."""
    import contextlib

    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:
        return contextlib.nullcontext()
    if not _THREADPOOLS:
        _THREADPOOLS.append(ThreadpoolController())
    return _THREADPOOLS[0].limit(limits=1)


def _angular_velocity(rot: np.ndarray, fps: float) -> np.ndarray:
    """(T, 3) world angular velocity of a sequence of world rotations (central differences)."""
    from physmodpo_core.rotations import matrix_to_quat, quat_to_axis_angle

    out = np.zeros((rot.shape[0], 3))
    if rot.shape[0] < 2:
        return out
    rel = rot[1:] @ np.swapaxes(rot[:-1], -1, -2)  # R_{t+1} R_t^T
    w = quat_to_axis_angle(matrix_to_quat(rel)) * fps
    out[1:-1] = 0.5 * (w[1:] + w[:-1])
    out[0], out[-1] = w[0], w[-1]
    return out


def ground_planted_feet(sole_heights: np.ndarray, contact: np.ndarray, smooth_frames: float = 2.0,
                        limit: float = 0.05) -> np.ndarray:
    """(T,) vertical offsets that put the reference's planted feet on the floor frame by frame.

    Where some foot is planted the offset cancels the lowest planted sole's height (capture
    noise leaves feet hovering or sinking by a few cm); in between it is interpolated; the
    result is smoothed and bounded by ``limit``.
    """
    from physmodpo_core.tracking import gaussian_smooth

    t = np.arange(sole_heights.shape[0])
    low = np.where(contact, sole_heights, np.inf).min(axis=1)
    known = np.isfinite(low)
    if not known.any():
        return np.zeros(len(t))
    off = np.interp(t, t[known], -low[known])
    return np.clip(gaussian_smooth(off[:, None], smooth_frames)[:, 0], -limit, limit)


def _norms(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=-1)`` of a real array, without its overhead (the same results)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1))


class _Episode:
    """State shared by the MuJoCo and PyBullet episode loops (simulator-neutral parts)."""

    def __init__(self, embodiment, model, reference, condition, params: WBCParams, scratch=None, ctrl=None):
        import mujoco

        from physmodpo_core.diagnostics import body_ids
        from physmodpo_core.tracking import FailureMonitor, foot_contacts_from_reference

        from . import _wbc_kernels
        from ._wbc import (CompiledReference, Contacts, PointTasks, ReferenceBodies, WBCGains, WholeBodyController,
                           frame_gradient)

        self.mj = mujoco
        self._kernels, self._contacts_type = _wbc_kernels, Contacts  # (imported here: the plugin loads without numba)
        self._point_tasks = PointTasks
        self._no_tasks = PointTasks(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                                    np.zeros(0))
        self.emb, self.model, self.p = embodiment, model, params
        self.motion = reference  # what the errors are measured against
        gains = WBCGains(params.root_freq, params.joint_freq, params.foot_freq, 1.0,
                         params.w_root, params.w_joint, params.w_foot, params.w_target, params.mu,
                         com_freq=params.com_freq, cop_margin=params.cop_margin, joint_qp=params.joint_qp,
                         w_com=params.w_com, w_angmom=params.w_angmom,
                         torque_limit_passes=params.torque_limit_passes, w_torque_limit=params.w_torque_limit)
        if ctrl is not None and ctrl.model is model and ctrl.g == gains and ctrl.embodiment is embodiment:
            ctrl.reset()  # one kept from an earlier episode (built the same way)
        else:
            ctrl = WholeBodyController(embodiment, model, gains)
        self.ctrl = ctrl
        skel = embodiment.skeleton
        self.body_ids = np.asarray(body_ids(embodiment, model), dtype=np.int64)
        self.body_slot = {}
        for j, b in enumerate(self.body_ids.tolist()):
            self.body_slot.setdefault(b, j)
        self.foot_joint = [skel.index(f) if f in skel.joint_names else None for f in embodiment.feet]
        # reference foot contacts from the reference's own FK
        ref_pos = reference.positions
        heights = np.stack([self._ref_sole_heights(k) for k in range(len(embodiment.feet))], -1)
        speeds = np.stack([_norms(frame_gradient(ref_pos[:, j, :2]) * reference.fps)
                           if reference.n_frames > 1 else np.zeros(1) for j in self.foot_joint], -1)
        self.ref_contact = foot_contacts_from_reference(heights, speeds, params.contact_height,
                                                        params.contact_speed)
        if params.landing_height > 0:
            # a foot already at the floor while the capture still moves it (a landing or a push-off
            # smeared over a frame or two at 30 fps) supports the body too
            self.ref_contact |= foot_contacts_from_reference(heights, speeds, params.landing_height,
                                                             params.landing_speed)
        if params.flight_landing_height > 0:
            # the same for a run's landings and push-offs only: where the reference would otherwise
            # be in flight (in a walk a foot at the floor and still moving is a dragged swing foot)
            flight = ~self.ref_contact.any(axis=1, keepdims=True)
            self.ref_contact |= flight & foot_contacts_from_reference(heights, speeds, params.flight_landing_height,
                                                                      params.landing_speed)
        # the cleaned target: planted feet put exactly on the floor frame by frame
        self._target_sole: dict[int, np.ndarray] = {}  # foot -> (T, P, 3) sole corners of the target
        self.target = reference.translated(np.c_[
            np.zeros((reference.n_frames, 2)), ground_planted_feet(heights, self.ref_contact)])
        self.ref = CompiledReference(embodiment, model, self.target, smooth_s=params.smooth_s, edge=params.smooth_edge)
        if params.release_height > 0:
            # a foot the reference lifts (flat, without a speed yet) is released once it has risen
            # off the cleaned floor: held down, it would fight the reference's knee and hip
            low = np.stack([self._target_sole_z(k).min(-1) for k in range(len(embodiment.feet))], -1)
            self.ref_contact = foot_contacts_from_reference(np.where(self.ref_contact, low, np.inf), speeds,
                                                            params.release_height, np.inf)
        self.sole_down = self._sole_down(params.sole_tolerance)
        self.foot_ref = [ReferenceBodies(self._swing_target(k, params.swing_clearance), reference.fps,
                                         edge=params.smooth_edge)
                         for k in range(len(self.foot_joint))]
        self._foot_orientation = None  # the reference feet's rotations and angular velocities, when first needed
        self.com_ref = self.angmom_ref = None
        self.support_d = np.zeros((reference.n_frames, 2))  # the root and CoM targets' shift (support_shift)
        # the cleaned reference's angular momentum about its centre of mass, per frame (kg m^2/s): the
        # balance task's reference, and what the body's own is compared with (``angmom_error``)
        com, ang = self._reference_centroidal(scratch)
        self.angmom_frames = ang
        if params.balance:
            if params.support_shift:
                # the root and centre-of-mass targets move together (the joint and swing-foot targets
                # do not): where the reference's zero-moment point leaves its planted soles
                d = self._support_shift(com)
                dv = frame_gradient(d) * reference.fps if len(d) > 1 else np.zeros_like(d)
                da = frame_gradient(dv) * reference.fps if len(d) > 1 else np.zeros_like(d)
                self.ref.qpos[:, :2] += d
                self.ref.qvel[:, :2] += dv  # (a free joint's linear velocity is in the world frame)
                self.ref.qacc[:, :2] += da
                com = com.copy()
                com[:, :2] += d
                self.support_d = d
            self.com_ref = ReferenceBodies(com, reference.fps, smooth_frames=params.com_smooth_frames,
                                           edge=params.smooth_edge)
            self.angmom_ref = ReferenceBodies(ang, reference.fps, smooth_frames=params.com_smooth_frames,
                                              edge=params.smooth_edge)
        self.monitor = FailureMonitor(max_error=params.max_error)
        self.floor_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] == 0}
        self.floor_mask = np.asarray(model.geom_bodyid) == 0
        self._geom_body = np.ascontiguousarray(model.geom_bodyid, dtype=np.int32)
        self.foot_body_set = set(self.ctrl.feet)
        self._leg_dofs = {b: _chain_dofs(model, b) for b in self.ctrl.feet}
        self._swing_w: dict[bytes, np.ndarray] = {}
        self.foot_index = {b: k for k, b in enumerate(self.ctrl.feet)}
        self._feet_arr = np.asarray(self.ctrl.feet, dtype=np.int64)
        self._sole_stack = np.stack(self.ctrl.sole)  # (F, P, 3): the same number of sole corners on every foot
        self._all_feet = np.ones(len(self.ctrl.feet), bool)
        self._no_feet = np.zeros(len(self.ctrl.feet), bool)
        self._all_corners = np.ones(self._sole_stack.shape[:2], bool)
        self.ref_heights = ref_pos[..., 2]
        # masked mode: controlled targets
        self.targets = None
        if params.masked:
            if condition is None or not condition.has_control:
                raise ValueError("masked tracking needs a condition with controlled targets")
            self._prepare_targets(condition)

    def _support_shift(self, com: np.ndarray) -> np.ndarray:
        """(T, 2) the cart-table shift of the reference's centre of mass ``com`` (T, 3) that keeps its
        zero-moment point over the sole corners the reference has down
        (:func:`physmodpo_core.support.supported_shift`, margin ``support_margin``)."""
        from physmodpo_core.support import supported_shift

        # every foot's corners side by side, foot by foot: a frame's support in one indexing
        corners = np.stack([self._target_soles(k)[..., :2] for k in range(len(self.foot_joint))], 1)
        corners = corners.reshape(len(corners), -1, 2)
        down = self.sole_down.reshape(len(self.sole_down), -1)

        def support(t):
            return corners[t][down[t]]

        return supported_shift(com, self.motion.fps, self.ref_contact, support, self.p.support_margin,
                               clamp=self._kernels.clamp_to_polygon_kernel)

    def _reference_centroidal(self, scratch=None) -> tuple[np.ndarray, np.ndarray]:
        """(T, 3) whole-body centre of mass and (T, 3) angular momentum about it, of the cleaned reference
        (computed in ``scratch``, an ``MjData`` of the model whose state it overwrites, or a new one)."""
        data = self.mj.MjData(self.model) if scratch is None else scratch
        fn = self.ctrl._fn
        if fn is not None:
            return self._kernels.centroidal_mj(fn, self.model._address, data._address, data.qpos, data.qvel,
                                               data.subtree_com, data.subtree_angmom, self.ref.qpos, self.ref.qvel)
        com = np.zeros((self.ref.n_frames, 3))
        ang = np.zeros((self.ref.n_frames, 3))
        for t in range(self.ref.n_frames):
            data.qpos[:] = self.ref.qpos[t]
            data.qvel[:] = self.ref.qvel[t]
            self.mj.mj_kinematics(self.model, data)
            self.mj.mj_comPos(self.model, data)
            self.mj.mj_comVel(self.model, data)  # subtree_angmom needs the bodies' velocities
            self.mj.mj_subtreeVel(self.model, data)
            com[t] = data.subtree_com[1]
            ang[t] = data.subtree_angmom[1]
        return com, ang

    def _swing_target(self, k: int, clearance: float) -> np.ndarray:
        """(T, 3) Cartesian target of foot body k: the cleaned reference's, raised on the frames the
        foot swings so that its lowest sole corner is at least ``clearance`` above the floor.

        Captured swing feet often graze the floor (a toe dragged or put down while it still moves:
        20 to 37% of the swing frames of the walking test clips sit below it, by up to 4 cm).
        Followed as they are, the simulated foot catches on the floor with a force the controller
        did not plan for, and the body trips.
        """
        pos = self.target.positions[:, self.foot_joint[k]].copy()
        if clearance > 0:
            low = self._target_sole_z(k).min(-1)
            pos[:, 2] += np.where(self.ref_contact[:, k], 0.0, np.maximum(clearance - low, 0.0))
        return pos

    def _target_soles(self, k: int) -> np.ndarray:
        """:meth:`_sole_points` of the cleaned target, computed once per foot."""
        if k not in self._target_sole:
            self._target_sole[k] = self._sole_points(self.target, k)
        return self._target_sole[k]

    def _target_sole_z(self, k: int) -> np.ndarray:
        """(T, P) heights of foot k's sole corners in the cleaned target."""
        return self._target_soles(k)[..., 2]

    def _sole_points(self, motion, k: int) -> np.ndarray:
        """(T, P, 3) world positions of foot k's sole corners in ``motion``."""
        j = self.foot_joint[k]
        rot, pos = motion.world_rotations[:, j], motion.positions[:, j]
        return pos[:, None, :] + np.einsum("tij,pj->tpi", rot, self.ctrl.sole[k])

    def _sole_z(self, motion, k: int) -> np.ndarray:
        """(T, P) heights of foot k's sole corners in ``motion``."""
        return self._sole_points(motion, k)[..., 2]

    def _sole_down(self, tol: float) -> np.ndarray:
        """(T, F, P) which sole corners of each planted reference foot are down (near its lowest corner)."""
        out = []
        for k in range(len(self.foot_joint)):
            z = self._target_sole_z(k)
            out.append((z - z.min(-1, keepdims=True) < tol) & self.ref_contact[:, k, None])
        return np.stack(out, 1)

    def _ref_sole_heights(self, k: int) -> np.ndarray:
        """Lowest sole-point height of foot k over the reference frames."""
        return self._sole_z(self.motion, k).min(-1)

    def _prepare_targets(self, condition) -> None:
        skel = self.emb.skeleton
        keypoints = getattr(self.emb, "keypoints", {}) or {}
        from physmodpo_core.skeleton import SMPL_JOINTS

        # targets on the body's own joints, else on SMPL's (through the body's keypoints)
        n = condition.targets.shape[1]
        if n == len(skel.joint_names):
            names = skel.joint_names
        elif n == len(SMPL_JOINTS):
            names = SMPL_JOINTS
        else:
            raise ValueError(f"condition targets cover {n} joints; the body has {len(skel.joint_names)} "
                             f"and SMPL {len(SMPL_JOINTS)}")
        tasks = []
        for j in np.nonzero(condition.mask.any(0))[0]:
            body = keypoints.get(names[j], names[j])
            bid = self.mj.mj_name2id(self.model, self.mj.mjtObj.mjOBJ_BODY, body)
            if bid < 0:
                continue
            frames = np.nonzero(condition.mask[:, j])[0]
            tasks.append((bid, frames, condition.targets[:, j], j))
        self.targets = tasks
        self.target_fps = condition.fps

    def target_tasks(self, t: float, window: int = 3):
        """Cartesian tasks for controlled targets near time t (masked mode).

        Between two controlled frames at most :data:`TARGET_BRIDGE_S` apart the target moves along
        the line between them at its speed; elsewhere the nearest controlled frame within
        ``window`` frames holds still. (Held still everywhere, a target moving at 1 m/s was
        followed 13 cm behind at 15 rad/s.)"""
        out = []
        if not self.targets:
            return out
        f = t * self.target_fps
        bridge = TARGET_BRIDGE_S * self.target_fps
        for bid, frames, tgt, _ in self.targets:
            i = int(np.searchsorted(frames, f))
            if 0 < i < len(frames) and frames[i] - frames[i - 1] <= bridge:
                a, b = int(frames[i - 1]), int(frames[i])
                vel = (tgt[b] - tgt[a]) * (self.target_fps / (b - a))
                out.append((bid, tgt[a] + (f - a) / self.target_fps * vel, vel, np.zeros(3), self.p.w_target,
                            self.p.target_freq))
                continue
            k = int(np.argmin(np.abs(frames - f)))
            if abs(frames[k] - f) <= window:
                out.append((bid, tgt[frames[k]], np.zeros(3), np.zeros(3), self.p.w_target, self.p.target_freq))
        return out

    def control_error(self, data, t: float) -> float:
        errs = []
        f = int(round(t * self.target_fps))
        for bid, frames, tgt, _ in self.targets or ():
            if np.any(frames == f):
                errs.append(np.linalg.norm(data.xpos[bid] - tgt[f]))
        return float(np.mean(errs)) if errs else 0.0

    def frame_at(self, t: float) -> int:
        """The reference frame nearest time ``t`` (clamped to the clip)."""
        return min(max(int(round(t * self.motion.fps)), 0), self.motion.n_frames - 1)

    def contacts(self, data, t: float) -> "Contacts":
        """The points the feet the reference has planted may push on (see :meth:`_sole_contacts`; with
        ``sole_contacts`` off, the simulator's floor contacts on those feet)."""
        frame = self.frame_at(t)
        out = []
        model = self.model
        if self.p.sole_contacts:
            return self._sole_contacts(data, frame)
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            other = g2 if g1 in self.floor_geoms else g1 if g2 in self.floor_geoms else None
            if other is None:
                continue
            b = int(model.geom_bodyid[other])
            k = self.foot_index.get(b)
            if k is not None and (self.ref_contact[frame, k] or not self.p.contacts_from_reference):
                out.append((b, np.array(c.pos)))
        return self._contacts_type.of(out)

    def _sole_contacts(self, data, frame: int):
        """Sole corners of the feet that touch the floor, those the reference has down (:class:`Contacts`).

        A foot touches when MuJoCo reports a floor contact on it or a sole corner is within
        ``touch_distance`` of the floor. Corners still above the floor are brought down onto it,
        so a foot that lands on an edge is turned flat (or onto the reference's edge) under load
        and the support polygon is the reference's, not a single corner.
        """
        sole_contacts_kernel = self._kernels.sole_contacts_kernel
        feet = self._feet_arr
        planted = self.ref_contact[frame] if self.p.contacts_from_reference else self._all_feet
        down = self.sole_down[frame] if self.p.contacts_from_reference else self._all_corners
        touching = self._no_feet
        for _ in range(2):
            bodies, pts, heights, undecided = sole_contacts_kernel(data.xpos, data.xmat, feet, self._sole_stack,
                                                                   planted, down, float(self.p.touch_distance),
                                                                   touching)
            if not undecided:
                break
            # a planted foot above touch_distance touches if MuJoCo reports a floor contact on it
            touching = np.isin(feet, self.floor_contact_bodies(data))
            if not touching.any():
                break
        return self._contacts_type.from_arrays(bodies, pts, heights)

    def floor_contact_bodies(self, data) -> np.ndarray:
        """Bodies of the geoms in contact with the floor, one entry per contact."""
        if not data.ncon:
            return np.zeros(0, np.int64)
        return self._kernels.floor_contacts_kernel(np.ascontiguousarray(data.contact.geom[: data.ncon]),
                                                   self.floor_mask, self._geom_body)

    def centroidal_ref(self, t: float):
        """(com pos, vel, acc, angular momentum, its rate) of the reference at t, or None."""
        if self.com_ref is None:
            return None
        ang, ang_rate, _ = self.angmom_ref.at(t)
        return (*self.com_ref.at(t), ang, ang_rate)

    def orient_tasks(self, t: float, contacts=()):
        """Feet the reference has planted and that touch the floor turn towards the reference foot's
        orientation, so that a foot rolled onto an edge lies flat again."""
        if self.p.w_foot_orientation <= 0:
            return []
        frame = self.frame_at(t)
        touching = set(contacts.bodies.tolist())
        if self._foot_orientation is None:
            rot = [self.target.world_rotations[:, j] for j in self.foot_joint]
            self._foot_orientation = rot, [_angular_velocity(r, self.motion.fps) for r in rot]
        foot_rot, foot_omega = self._foot_orientation
        return [(b, foot_rot[k][frame], foot_omega[k][frame], self.p.w_foot_orientation)
                for k, b in enumerate(self.ctrl.feet) if b in touching and self.ref_contact[frame, k]]

    def step_offset(self, data, t: float) -> np.ndarray:
        """Horizontal shift of the swing feet's targets that catches a drifting body.

        Capture-point stepping: the swing foot lands displaced by the centre of mass's
        position error plus its velocity error times the pendulum time constant.
        """
        if self.com_ref is None or self.p.step_gain <= 0:
            return np.zeros(3)
        c = data.subtree_com[1]
        self.mj.mj_jacSubtreeCom(self.model, data, self.ctrl.jacp, 1)
        cd = self.ctrl.jacp @ data.qvel
        pos, vel, _ = self.com_ref.at(t)
        tc = np.sqrt(max(pos[2], 0.3) / 9.81)
        off = np.zeros(3)
        off[:2] = self.p.step_gain * ((c - pos)[:2] + tc * (cd - vel)[:2])
        norm = np.linalg.norm(off[:2])
        if norm > self.p.max_step_offset:
            off[:2] *= self.p.max_step_offset / norm
        return off

    def cart_tasks(self, data, t: float, contacts, shift=None):
        """Cartesian tasks: swing feet (shifted by capture-point stepping and a plan's ``shift``) and,
        in masked mode, the controlled targets (a list of tuples; else :class:`PointTasks`)."""
        supporting = set(contacts.bodies.tolist())
        swing = [(k, b) for k, b in enumerate(self.ctrl.feet) if b not in supporting]
        if not swing and not self.p.masked:
            return self._no_tasks
        off = self.step_offset(data, t) if len(supporting) < len(self.ctrl.feet) else np.zeros(3)
        if shift is not None:
            off = off + shift
        if self.p.masked:
            tasks = []
            for k, b in swing:
                pos, vel, acc = self.foot_ref[k].at(t)
                tasks.append((b, self._lifted(data, k, b, pos + off), vel, acc, self.p.w_foot))
            return tasks + self.target_tasks(t)
        n = len(swing)
        out = self._point_tasks.from_arrays(np.empty(n, np.int64), np.empty((n, 3)), np.empty((n, 3)),
                                            np.empty((n, 3)), np.full(n, float(self.p.w_foot)))
        for i, (k, b) in enumerate(swing):
            pva = self.foot_ref[k].rows_at(t)
            out.bodies[i] = b
            out.pos[i] = self._lifted(data, k, b, pva[0] + off)
            out.vel[i], out.acc[i] = pva[1], pva[2]
        return out

    def _lifted(self, data, k: int, b: int, pos: np.ndarray) -> np.ndarray:
        """Swing target ``pos`` of foot ``k`` (body ``b``), raised where the simulated foot touches the floor
        (a sole corner within ``touch_distance``) until that corner would be ``swing_lift`` above it: a foot
        that catches on the floor while it swings is lifted off instead of dragged."""
        lift = self.p.swing_lift
        if lift <= 0:
            return pos
        z = data.xpos[b, 2]
        low = z + float(np.min(self.ctrl.sole[k] @ data.xmat[b, 6:9]))
        if low < self.p.touch_distance and pos[2] < z + lift - low:
            pos = pos.copy()
            pos[2] = z + lift - low
        return pos

    def swing_weights(self, tasks):
        """Joint weights with the joints between the root and each swinging foot (the bodies of ``tasks``)
        at ``swing_joint_weight`` times their own, or None when no foot swings (or the factor is 1).

        A swinging leg follows its foot's Cartesian task, not its captured joint angles: those angles
        often put the toe through the floor (a dragged toe), and followed stiffly they press it down
        until friction holds the foot back and the step never lands (every walking clip fell within
        about 1 s that way). The posture of the stance leg and the body is unchanged."""
        f = self.p.swing_joint_weight
        if f == 1.0 or not len(tasks):
            return None
        bodies = tasks.bodies
        key = bodies.tobytes()
        w = self._swing_w.get(key)
        if w is None:
            w = self.ctrl.w_diag.copy()
            for b in bodies.tolist():
                d = self._leg_dofs.get(b)
                if d is not None:
                    w[d] = self.ctrl.w_diag[d] * f
            self._swing_w[key] = w
        return w

    def bad_contact(self, data, frame: int) -> str:
        """Name of a non-foot body touching the floor where the reference body is not near it."""
        for b in self.floor_contact_bodies(data).tolist():
            if b in self.foot_body_set:
                continue
            j = self.body_slot.get(b)
            if j is not None and self.ref_heights[frame, j] < self.monitor.ground_clearance + 0.1:
                continue
            return self.mj.mj_id2name(self.model, self.mj.mjtObj.mjOBJ_BODY, b) or f"body {b}"
        return ""

    def body_error(self, data, frame: int) -> float:
        """Mean body position error of the simulated state against the reference frame, m."""
        from physmodpo_core.tracking import body_position_error

        return float(body_position_error(data.xpos[self.body_ids], self.motion.positions[frame]))

    def check(self, data, frame: int, t: float) -> tuple[bool, float]:
        """Failure checks at a frame time; returns (ok, body error).

        The same checks as :meth:`FailureMonitor.check_state` and :meth:`FailureMonitor.check_pose`
        in that order, their measures computed in one compiled call (:func:`frame_check_kernel`).
        """
        q_ref, _, _ = self.ref.at(t)
        state, err, tilt = self._kernels.frame_check_kernel(data.qpos, data.qvel, data.xpos, self.body_ids,
                                              self.motion.positions[frame], q_ref[3:7])
        if state:
            self.monitor._fail("nan" if state == 1 else "divergence", frame)
            return False, float("nan")
        check_err = self.control_error(data, t) if self.p.masked else err
        ok = self.monitor.check_pose_tilt(float(data.qpos[2]), float(q_ref[2]), tilt, check_err,
                                          self.bad_contact(data, frame), frame)
        return ok, err

    def predicted_ctrl(self, data, tau, qacc, kp, kd, n_sub: int, h: float) -> np.ndarray:
        """(n_sub, nu) ctrl for the physics steps of a control interval from the state ``data`` (step
        ``k`` starts ``k h`` seconds into it).

        The actuators compute ``kp * (ctrl - q) - kd * qdot`` with the damping implicit (on the
        step's end velocity), so this ctrl gives exactly ``tau`` while the body follows the
        trajectory the controller predicted (``q0 + v0 s + qacc s^2 / 2``) and a PD correction
        towards it otherwise. (Compiled: :func:`~physmodpo_plugins.trackers._wbc_kernels.state_ctrl_kernel`.)
        """
        c = self.ctrl
        return self._kernels.state_ctrl_kernel(data.qpos, data.qvel, c.act_qpos, c.act_dof,
                                               np.ascontiguousarray(tau, dtype=np.float64), qacc, kp, kd, float(h),
                                               int(n_sub))


def reference_wrench_residual(embodiment, reference, params: WBCParams | None = None) -> np.ndarray:
    """(T, 2) how far each frame of a reference is from being dynamically feasible for the body.

    Per frame, the wrench the root needs for the reference's accelerations (the free-joint rows
    of inverse dynamics, ``M[:6] qacc + h[:6]``, on the cleaned, smoothed reference the tracker
    follows) is matched as well as it can be by friction-pyramid forces (coefficient ``mu``) at
    the sole corners the tracker would plant (non-negative least squares). Column 0 is the
    unmatched force and column 1 the unmatched moment, both divided by the body's weight
    (so column 1 is in metres: how far the centre of pressure would have to leave the support).
    A reference a body without external help can perform has both near zero on every frame;
    no controller can track the frames where they are not without deviating from them.
    (``support_shift`` is off here: it is the tracker's answer to those frames, and as a rigid shift
    of the whole reference, feet and all, it would only add its own acceleration.)
    """
    import dataclasses

    import mujoco
    from scipy.optimize import nnls

    params = dataclasses.replace(params or WBCParams(), support_shift=False)
    model, _, _ = prepare_model(embodiment, params)
    ep = _Episode(embodiment, model, reference, None, params)
    data = mujoco.MjData(model)
    M = np.zeros((model.nv, model.nv))
    weight = ep.ctrl.mass * 9.81
    out = np.zeros((reference.n_frames, 2))
    for f in range(reference.n_frames):
        q, v, a = ep.ref.at(f / reference.fps)
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        wrench = M[:6] @ a + data.qfrc_bias[:6]
        cols = []
        for k, b in enumerate(ep.ctrl.feet):
            if not ep.ref_contact[f, k]:
                continue
            for p_, down in zip(ep.ctrl.sole_world(data, k), ep.sole_down[f, k]):
                if down:
                    J, _ = ep.ctrl._body_jac(data, b, p_, rot=False)
                    cols.append((J.T @ ep.ctrl.pyramid)[:6])
        if cols:
            G = np.hstack(cols)
            beta, _ = nnls(G, wrench, maxiter=50 * G.shape[1])
            r = G @ beta - wrench
        else:
            r = -wrench
        # free-joint rows: world force, then torque in the root frame (its norm is frame-free)
        out[f] = np.linalg.norm(r[:3]) / weight, np.linalg.norm(r[3:6]) / weight
    return out


class _MujocoPlant:
    """MuJoCo as the plant: the controller's data is the simulated body itself.

    A control step is ``begin`` (``mj_step1``: the position- and velocity-dependent quantities
    the controller reads), the controller, then ``advance``, which finishes the first physics
    step with ``mj_step2`` under the new ctrl: the same result as ``mj_forward`` followed by
    ``mj_step``, without computing the first step's kinematics twice.
    """

    def __init__(self, model, kp, kd):
        import mujoco

        self.mj = mujoco
        self.model, self.kp, self.kd = model, kp, kd
        # mj_step2 integrates with Euler or the implicit integrators only (RK4 needs mj_step)
        self.split = int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)
        self.physics_seconds = 0.0  # wall time inside MuJoCo's step functions (the raw simulation)

    def reset(self, data, qpos, qvel) -> None:
        data.qpos[:] = qpos
        data.qvel[:] = qvel

    def begin(self, data) -> None:
        """Brings ``data`` up to date at the current state for a control step."""
        import mujoco

        if self.split:
            t0 = time.perf_counter()
            mujoco.mj_step1(self.model, data)  # the first half of the interval's first physics step
            self.physics_seconds += time.perf_counter() - t0
        else:
            mujoco.mj_forward(self.model, data)

    def advance(self, data, ep, tau, qacc, n_sub: int) -> None:
        """``n_sub`` physics steps under the controller's torques; ``begin`` must have run at this state."""
        mj, model = self.mj, self.model
        ctrl = ep.predicted_ctrl(data, tau, qacc, self.kp, self.kd, n_sub, model.opt.timestep)
        out = data.ctrl
        clock, spent = time.perf_counter, 0.0
        for k in range(n_sub):
            out[:] = ctrl[k]
            t0 = clock()
            if k == 0 and self.split:
                mj.mj_step2(model, data)
            else:
                mj.mj_step(model, data)
            spent += clock() - t0
        self.physics_seconds += spent

    def close(self) -> None:
        pass


class _Lookahead:
    """Predictive sampling over target shifts: balance with lookahead, on top of the reactive controller.

    Every ``lookahead_every`` seconds the current state is copied into a scratch simulation and
    ``lookahead_samples`` candidate plans are rolled out for ``lookahead_horizon`` seconds with the
    same controller at the same control rate, the physics stepping at the plant's rate or at
    ``lookahead_physics_hz``: the previous plan (decayed), no shift, and the previous plan plus Gaussian
    noise (``lookahead_sigma``); while the previous plan's own rollout costs less than
    ``lookahead_tolerance`` (or, with ``lookahead_drift``, less than the body's present error
    plus that) it is kept without trying the others, and sampling stops at the first candidate
    that costs less than ``lookahead_accept`` (or that same bound). A plan shifts the root and
    centre-of-mass targets and the swing-foot targets horizontally (see :meth:`MujocoWBC._control`),
    which is how a body that has drifted from the reference steps and leans to recover instead of
    falling. The plan with the lowest cost (mean body error against the reference over the
    horizon, and a fall penalty for every step lost) is applied until the next replanning. Where
    the first candidate is the plan the body followed since the last replanning (no shift: a
    decayed zero) and that plan's rollout predicted the body's present state (to
    ``lookahead_continue``; exactly, where the rollouts step the plant's own model), its rollout
    is continued by the steps since rather than redone: the same costs for a fraction of the
    steps (a standing clip that never needs a shift tracks about 10 times faster). The
    rollouts use the MuJoCo model whatever the plant (for PyBullet, model-predictive control with
    a model of the plant), and only joint torques ever act on the body. Deterministic for a given
    seed.
    """

    def __init__(self, tracker, ep, model, kp, kd, seed: int):
        # Rollouts at the tracker's control rate, the physics at lookahead_physics_hz (the plant's
        # rate by default): at 240/30 Hz (control at half rate too) they predicted the body too
        # poorly (walking success 0.27 against 0.67).
        self.tr, self.ep = tracker, ep
        self.p = p = tracker.params
        self.n_sub = p.rollout_substeps
        self.model = model = tracker._at_rate(model, self.n_sub * p.control_hz)
        self.scratch = tracker._data(model)
        self.plant = _MujocoPlant(model, kp, kd)
        self.rng = np.random.default_rng(seed)
        self.interval = 1.0 / p.control_hz
        self.steps = max(int(round(p.lookahead_horizon * p.control_hz)), 1)
        self.every = max(int(round(p.lookahead_every * p.control_hz)), 1)  # control steps between replannings
        self.rollouts, self.seconds, self.reused, self.pruned_steps, self.continued = 0, 0.0, 0, 0, 0
        self.rollout_steps = 0  # control steps simulated in rollouts
        # (time, plan, per-step costs, predicted states, end) of the rollout that chose the plan in use
        # (see _roll), and in the tail that rollout's state at its end
        self.kept = None
        self.last_steps: list[float] = []
        self.last_states: dict = {}  # step -> (qpos, qvel) the last rollout predicted at the replanning times
        self.last_end = "horizon"
        self.tail = tracker._data(model) if p.lookahead_continue > 0 else None

    def cost(self, data, t0: float, shift: np.ndarray, bound: float = np.inf) -> float:
        """Mean body error over the horizon (per control step; in masked mode the controlled targets'
        error plus a tenth of it), plus 1 m for every step after a fall. The per-step costs of the
        last rollout stay in :attr:`last_steps` (a fall fills the lost steps with 1 m).

        A rollout stops early, returning ``inf``, once its costs so far already exceed ``bound``
        over the whole horizon: errors are never negative, so its final cost could only be higher
        (the plan chosen is the same as without the bound; only fewer steps are simulated).
        """
        import mujoco

        mujoco.mj_copyData(self.scratch, self.model, data)
        return self._roll(self.scratch, t0, 0, [], {}, shift, bound)

    def _roll(self, d, t0: float, s0: int, steps: list, states: dict, shift: np.ndarray,
              bound: float = np.inf) -> float:
        """Rolls ``d`` (the state at step ``s0`` of a rollout that starts at ``t0``; ``steps`` its costs
        so far, ``states`` the states it predicted so far) out to the horizon under ``shift``; see
        :meth:`cost`. Leaves in :attr:`last_states` the states the rollout predicts for the next
        replanning times (``states`` with this part's added), and in :attr:`last_end` how it ended:
        "horizon" (``d`` is then the state at its end), "clip", "fall" or "pruned"."""
        ep = self.ep
        limit = 0.8 * self.p.max_error
        stop = bound * self.steps * (1.0 + 1e-9)  # a margin over rounding: never prunes the best plan
        total = float(sum(steps))
        self.last_states, self.last_end = states, "horizon"
        n0 = int(round(t0 / self.interval))  # times as the main loop computes them (step * interval), so
        for s in range(s0, self.steps):      # that a frame index rounded at a half frame is the same
            t = (n0 + s) * self.interval
            f = int(round(t * ep.motion.fps))
            if f >= ep.motion.n_frames:
                self.last_steps, self.last_end = steps, "clip"
                return sum(steps) / max(s, 1)
            if s and s % self.every == 0:
                states[s] = (d.qpos.copy(), d.qvel.copy())
            # (also at s = 0: the copied state may come from another model, PyBullet's synchronised view)
            self.plant.begin(d)
            err = ep.body_error(d, f)
            if not np.isfinite(err) or (err > limit and not self.p.masked) or d.xmat[1, 8] < 0.5:
                steps += [1.0] * (self.steps - s)  # diverged, lost or tipped over
                self.last_end = "fall"
                break
            c = self._step_cost(d, t, err)
            steps.append(c)
            total += c
            if total > stop:  # the final cost (total / steps, or / fewer steps at the clip's end) > bound
                self.last_steps, self.last_end = steps, "pruned"
                self.pruned_steps += self.steps - s - 1
                return np.inf
            tau, qacc, _ = self.tr._control(ep, d, t, shift)
            self.plant.advance(d, ep, tau, qacc, self.n_sub)
            self.rollout_steps += 1
        self.last_steps = steps
        return sum(steps) / self.steps

    def _step_cost(self, d, t: float, err: float | None = None) -> float:
        """A rollout's cost of the state ``d`` at time ``t``: the body error (``err`` where already
        measured); in masked mode the controlled targets' error plus a tenth of it (the controlled
        targets are what is tracked, the posture only loosely)."""
        if err is None:
            err = self.ep.body_error(d, self.ep.frame_at(t))
        return self.ep.control_error(d, t) + 0.1 * err if self.p.masked else err

    def _continued(self, data, t: float, plan: np.ndarray) -> float | None:
        """The cost of ``plan`` from the state ``data`` at ``t``, from the kept rollout where that rollout
        ran ``plan`` from an earlier replanning and predicted this state to within
        ``lookahead_continue``: only the steps past its end are simulated. None where it cannot be."""
        tol = self.p.lookahead_continue
        if tol <= 0 or self.kept is None:
            return None
        t_plan, kept_plan, steps, kept_states, end = self.kept
        k = int(round((t - t_plan) / self.interval))
        state = kept_states.get(k)
        if end not in ("horizon", "clip") or state is None or not np.array_equal(kept_plan, plan):
            return None
        q, v = state
        if np.max(np.abs(data.qpos - q)) > tol or np.max(np.abs(data.qvel - v)) * self.interval > tol:
            return None
        self.continued += 1
        states = {s - k: x for s, x in kept_states.items() if s > k}
        if end == "clip":
            self.last_steps, self.last_states, self.last_end = list(steps[k:]), states, "clip"
            return sum(self.last_steps) / max(len(self.last_steps), 1)
        # the kept rollout's end state is where this one's last k steps start
        return self._roll(self.tail, t, self.steps - k, list(steps[k:]), states, plan)

    def _outcome(self, in_tail: bool = False) -> tuple:
        """The last rollout's (per-step costs, predicted states, end), for :attr:`kept`. Call it when that
        rollout is the best so far: its end state is then copied from the scratch into the tail
        (unless it ran there)."""
        import mujoco

        if self.last_end == "horizon" and self.tail is not None and not in_tail:
            mujoco.mj_copyData(self.tail, self.model, self.scratch)
        return self.last_steps, self.last_states, self.last_end

    def _still_good(self, t: float, previous: np.ndarray) -> bool:
        """Whether the rollout that chose ``previous`` still predicts it to stay within tolerance for at
        least ``lookahead_reuse`` seconds (or to the clip's end): then no new rollout is needed."""
        if self.p.lookahead_reuse <= 0 or self.kept is None:
            return False
        t_plan, plan, steps = self.kept[:3]
        if not np.array_equal(plan, previous):
            return False
        k = int(round((t - t_plan) / self.interval))
        rest = steps[k:]
        to_end = int((self.ep.motion.duration - t) / self.interval)
        need = min(int(round(self.p.lookahead_reuse / self.interval)), to_end)
        return len(rest) >= max(need, 1) and float(np.mean(rest)) < self.p.lookahead_tolerance

    def plan(self, data, t: float, previous: np.ndarray) -> np.ndarray:
        if self._still_good(t, previous):
            self.reused += 1
            return previous
        t0 = time.perf_counter()
        n = self.p.lookahead_samples
        cands = [0.8 * previous, np.zeros(4)][:n]
        cost = self._continued(data, t, cands[0])
        continued = cost is not None
        if not continued:
            cost = self.cost(data, t, cands[0])
        costs, best, kept = [cost], 0, self._outcome(in_tail=continued)
        # good enough to keep unsampled: under the tolerance, or (lookahead_drift) no worse than now
        enough, accept = self.p.lookahead_tolerance, self.p.lookahead_accept
        if self.p.lookahead_drift > 0:
            enough = max(enough, self._step_cost(data, t) + self.p.lookahead_drift)
            accept = max(accept, enough)
        if costs[0] >= enough:
            while len(cands) < n:  # (all drawn first: stopping early leaves the draws of later plannings as they were)
                cands.append(previous + self.rng.normal(0.0, self.p.lookahead_sigma, 4))
            for c in cands[1:]:
                costs.append(self.cost(data, t, c, bound=min(costs)))
                if costs[-1] < costs[best]:
                    best, kept = len(costs) - 1, self._outcome()
                if costs[best] < accept:
                    break
        else:
            cands = cands[:1]
        self.rollouts += len(costs)
        self.seconds += time.perf_counter() - t0
        self.kept = (t, cands[best], *kept)
        return cands[best]


def _chain_dofs(model, body: int) -> np.ndarray:
    """Indices of the joint degrees of freedom between the floating root and ``body`` (its leg)."""
    dofs = []
    while body > 0:
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            if model.jnt_type[j] == 0:  # the free joint: the root
                return np.array(sorted(dofs), dtype=np.int64)
            n = 3 if model.jnt_type[j] == 1 else 1  # a ball joint has three
            dofs.extend(range(int(model.jnt_dofadr[j]), int(model.jnt_dofadr[j]) + n))
        body = int(model.body_parentid[body])
    return np.array(sorted(dofs), dtype=np.int64)


def _take(pool: dict, model):
    """One of the objects ``pool`` keeps for ``model`` (id(model) -> (model, list)), or None."""
    kept = pool.get(id(model))
    return kept[1].pop() if kept is not None and kept[1] else None


def _keep(pool: dict, model, *objs) -> None:
    """Keeps ``objs`` in ``pool`` for ``model`` (the model is held too, so that its id stays its own)."""
    pool.setdefault(id(model), (model, []))[1].extend(objs)


class MujocoWBC:
    """Whole-body tracker in MuJoCo (see the module docstring)."""

    simulator = "mujoco"

    def __init__(self, params: WBCParams | None = None, name: str = "mujoco-wbc"):
        self.params = params or WBCParams()
        self.name = name
        self._models: dict[int, tuple] = {}
        self._spare: dict[int, tuple] = {}  # id(model) -> (model, MjData kept from finished tracks)
        self._spare_controllers: dict[int, tuple] = {}  # id(model) -> (model, controllers of finished episodes)
        self._rates: dict[tuple, tuple] = {}  # (id(model), Hz) -> (model, its copy stepping at that rate)

    def _data(self, model, reset: bool = True):
        """An ``MjData`` of ``model`` in its reset state (``mj_resetData``, the state a new one starts in),
        kept from a finished track where there is one: making one costs about 0.4 ms, a tenth of a
        short clip's tracking. With ``reset`` False a kept one comes as it was left (for scratch work
        followed by a reset). Hand it back with :meth:`_release`."""
        import mujoco

        data = _take(self._spare, model)
        if data is None:
            return mujoco.MjData(model)
        if reset:
            mujoco.mj_resetData(model, data)
        return data

    def _release(self, model, *datas) -> None:
        _keep(self._spare, model, *datas)

    def _controller(self, model):
        """A controller kept from a finished episode on ``model`` (the episode resets it), or None."""
        return _take(self._spare_controllers, model)

    def _model(self, embodiment):
        """``(model, kp, kd)`` of ``embodiment`` (:meth:`_build_model`, made once per embodiment and kept)."""
        key = id(embodiment)
        if key not in self._models:
            self._models[key] = (embodiment,) + self._build_model(embodiment)
        return self._models[key][1:]

    def _build_model(self, embodiment):
        """The controller's (and here the plant's) model of ``embodiment``: :func:`prepare_model`."""
        return prepare_model(embodiment, self.params)

    def track(self, reference, embodiment, *, condition=None, seed: int = 0):
        """Track ``reference`` on ``embodiment``; never raises for a bad motion (see the Tracker protocol)."""
        from physmodpo_core.tracking import FailureMonitor, assemble_result
        from physmodpo_core.types import TrackResult

        t0 = time.perf_counter()
        info = {"tracker": self.name, "simulator": self.simulator, "physics_hz": self.params.physics_hz,
                "control_hz": self.params.control_hz, "seed": seed}
        try:
            with _one_blas_thread():  # small dense solves: threads only cost time
                return self._track(reference, embodiment, condition, info, t0)
        except Exception as e:  # a tracker never crashes the loop
            mon = FailureMonitor()
            mon.reason, mon.frame = f"exception: {type(e).__name__}: {e}", 0
            try:
                return assemble_result(embodiment, reference, [], {}, mon, info)
            except Exception:
                return TrackResult(reference=reference, motion=reference.slice(0, 1), success=False,
                                   failure_reason=mon.reason, failure_frame=0, info=info)

    def _plant(self, embodiment, model, kp, kd):
        return _MujocoPlant(model, kp, kd)

    def _rollout_model(self, embodiment, model):
        """The MuJoCo model the lookahead rolls its candidate plans out in (here the plant's own)."""
        return model

    def _at_rate(self, model, hz: int):
        """``model``, or a copy of it stepping at ``hz`` (made once per model and rate)."""
        if abs(model.opt.timestep * hz - 1.0) < 1e-12:
            return model
        key = (id(model), int(hz))
        if key not in self._rates:
            fast = copy.copy(model)
            fast.opt.timestep = 1.0 / hz
            self._rates[key] = (model, fast)  # (the model is held too, so that its id stays its own)
        return self._rates[key][1]

    def _track(self, reference, embodiment, condition, info, t0):
        import mujoco

        from physmodpo_core.tracking import assemble_result

        model, kp, kd = self._model(embodiment)
        data = self._data(model, reset=False)  # the controller's view of the body (the plant itself in MuJoCo)
        ep = _Episode(embodiment, model, reference, condition, self.params, scratch=data, ctrl=self._controller(model))
        mujoco.mj_resetData(model, data)  # (the episode's set-up used it as scratch)
        plant = self._plant(embodiment, model, kp, kd)
        planner = _Lookahead(self, ep, self._rollout_model(embodiment, model), kp, kd, int(info.get("seed", 0))) \
            if self.params.lookahead_samples > 0 else None
        try:
            q0, v0, _ = ep.ref.at(0.0)
            plant.reset(data, q0, v0)
            n_sub = self.params.physics_hz // self.params.control_hz
            interval = 1.0 / self.params.control_hz
            n_frames = reference.n_frames
            duration = (n_frames - 1) / reference.fps
            frames_q = []
            diag = {"wrench_residual": [], "torque_saturation": [], "contacts": [], "sim_body_error": [],
                    "angmom_error": []}
            next_frame, step, solve_time, last = 0, 0, 0.0, {}
            shift = np.zeros(4)
            while True:
                t = step * interval
                plant.begin(data)
                if t + 1e-9 >= next_frame / reference.fps:
                    ok, err = ep.check(data, next_frame, t)
                    if not ok:
                        break
                    frames_q.append(data.qpos.copy())
                    diag["sim_body_error"].append(err)
                    diag["wrench_residual"].append(last.get("wrench_residual", 0.0))
                    diag["torque_saturation"].append(last.get("torque_saturation", 0.0))
                    diag["contacts"].append(last.get("n_contacts", 0))
                    mujoco.mj_subtreeVel(model, data)  # (an output only: nothing the controller reads)
                    diag["angmom_error"].append(float(np.linalg.norm(data.subtree_angmom[1]
                                                                     - ep.angmom_frames[next_frame])))
                    next_frame += 1
                    if next_frame >= n_frames:
                        break
                if t > duration + 1e-9:
                    break
                if planner is not None and step % planner.every == 0:
                    shift = planner.plan(data, t, shift)
                s0 = time.perf_counter()
                tau, qacc, cinfo = self._control(ep, data, t, shift)
                solve_time += time.perf_counter() - s0
                last = cinfo
                plant.advance(data, ep, tau, qacc, n_sub)
                step += 1
        finally:
            plant.close()
            # kept for the next track (reset when taken: whatever state this one left them in)
            self._release(model, data)
            if planner is not None:
                self._release(planner.model, *[d for d in (planner.scratch, planner.tail) if d is not None])
            _keep(self._spare_controllers, model, ep.ctrl)
        info.update({"wall_seconds": time.perf_counter() - t0, "controller_seconds": solve_time,
                     "physics_seconds": plant.physics_seconds, "control_steps": step,
                     "reference_limit_clipped": ep.ref.limit_clipped,
                     # how far the support shift moved the root and centre-of-mass targets, m
                     "support_shift_max": float(_norms(ep.support_d).max(initial=0.0)),
                     "support_shift_mean": float(_norms(ep.support_d).mean()) if len(ep.support_d) else 0.0})
        if planner is not None:
            info.update({"lookahead_rollouts": planner.rollouts, "lookahead_seconds": planner.seconds,
                         "lookahead_pruned_steps": planner.pruned_steps, "lookahead_steps": planner.rollout_steps,
                         "lookahead_reused": planner.reused, "lookahead_continued": planner.continued,
                         "lookahead_physics_hz": planner.n_sub * self.params.control_hz})
        return assemble_result(embodiment, reference, frames_q, diag, ep.monitor, info, condition=condition)

    def _control(self, ep, data, t: float, shift: np.ndarray):
        """One control step at time t: torques, predicted accelerations and solver info.

        ``shift`` (4,) is the lookahead plan: a horizontal shift of the root and centre-of-mass
        targets (first two) and of the swing-foot targets (last two), metres; zeros follow the
        reference as it is. (Sampling a tilt of the root target as well did not help: walking
        success 0.53 against 0.60.)
        """
        q_ref, v_ref, a_ref = ep.ref.at(t)
        com = ep.centroidal_ref(t)
        if shift[0] or shift[1]:
            q_ref[:2] += shift[:2]  # (a fresh array)
            if com is not None:
                com = (com[0] + np.array((shift[0], shift[1], 0.0)),) + tuple(com[1:])
        contacts = ep.contacts(data, t)
        foot_shift = np.array((shift[2], shift[3], 0.0)) if (shift[2] or shift[3]) else None
        tasks = ep.cart_tasks(data, t, contacts, foot_shift)
        return ep.ctrl.solve(data, q_ref, v_ref, a_ref, contacts, tasks, joint_weight=self._joint_weight(ep, tasks),
                             com_ref=com, orient_tasks=ep.orient_tasks(t, contacts))

    def _joint_weight(self, ep, tasks=()):
        """The joint-space task weights of this step (None: the controller's own): in masked mode a loose
        posture; else the swinging legs' joints weighted down (:meth:`_Episode.swing_weights`)."""
        if not self.params.masked:
            return ep.swing_weights(tasks)
        w = ep.ctrl.w_diag.copy()
        w[6:] *= self.params.posture_weight  # the posture is only a loose preference
        w[:3] *= 0.1  # the root goes where the controlled targets and balance take it
        return w


@hookimpl
def physmodpo_register_trackers(register):
    register("mujoco-wbc", factory=lambda p: MujocoWBC(p, "mujoco-wbc"), params=WBCParams,
             summary="whole-body controller in MuJoCo: contact forces in friction cones, torque limits, no training")
    register("mujoco-hover", factory=lambda p: MujocoWBC(_masked(p), "mujoco-hover"), params=WBCParams,
             summary="masked whole-body tracking in MuJoCo: follows only the controlled targets, keeps balance")


def _masked(p: WBCParams) -> WBCParams:
    from dataclasses import replace

    return replace(p, masked=True)
