"""A whole-body controller on the embodiment's MuJoCo model, shared by the MuJoCo and PyBullet trackers.

At each control step, from the current state and the reference at that time:

1. **desired accelerations**: PD feedback plus the reference's own acceleration, for the
   root (position and orientation, world frame), every hinge, and Cartesian tasks on the
   swing feet (and, in masked mode, on the controlled bodies);
2. **contacts**: the points the body may push on (sole corners of the supporting feet), each
   with a no-slip constraint (zero acceleration; a corner still above the floor is brought
   down onto it) and a friction pyramid (coefficient ``mu``) for its force;
3. **accelerations and contact forces together** (``joint_qp``, the default): for given
   pyramid coefficients ``beta`` the accelerations closest to the desired ones that satisfy,
   exactly, the root's equations of motion and the contact constraints are an equality-
   constrained least-squares solve (by its Schur complement), affine in ``beta``; substituted
   into the tracking cost, plus a balance task on the centre-of-mass acceleration
   (``m a = sum f + m g``, also affine in ``beta``), this gives a small QP in ``beta >= 0``
   alone (an active-set solve, :func:`bounded_qp`, warm-started from the previous step's active
   set). The body is never pushed by anything but the floor, and the centre of pressure stays
   in the support polygon by construction. (``joint_qp=False``: the older two-stage law, forces first from a
   centroidal balance law with the centre of pressure clamped into the support polygon, then
   the accelerations under them);
4. **torques**: inverse dynamics of those accelerations on the actuated rows, clipped to the
   torque limits.

Between control steps the torque is held and a low-level joint PD (run inside the simulator
at physics rate) corrects deviations from the trajectory the controller predicted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scipy.optimize import nnls

from physmodpo_core.feet import clamp_to_polygon
from physmodpo_core.rotations import matrix_to_quat, quat_to_axis_angle
from physmodpo_core.tracking import Reference, TimeCache, interpolation_point

from ._wbc_kernels import (JOINT_QP_GAINS, bounded_qp_kernel, com_feedback_mj, contact_rows_kernel, contact_rows_mj,
                           desired_qacc_kernel, desired_qacc_mj, edge_columns, force_stage, joint_qp_mj,
                           joint_qp_tasks_mj, model_functions, reference_at_kernel, bodies_at_kernel, schur_stage,
                           torques_kernel, central_velocities_mj)

__all__ = ["WBCGains", "WholeBodyController", "ReferenceBodies", "CompiledReference", "Contacts", "PointTasks",
           "CONSTRAINT_REG", "frame_gradient"]

#: Regularisation of the equality constraints in the KKT solves (dynamics rows and no-slip contact
#: rows): ``E x - e = -CONSTRAINT_REG * multipliers``. Three sole points per rigid foot give nine
#: rows for six degrees of freedom, and the "bring a raised corner down" terms can make them
#: incompatible (an H1 foot cannot roll: it has no ankle-roll joint). At 1e-8 such a system was
#: solved exactly and returned joint accelerations of ~900 rad/s^2 and torques 7x the limits on a
#: standing H1; at 1e-3 it is met in the least-squares sense (SMPL and G1 results unchanged).
CONSTRAINT_REG = 1e-3


@dataclass(frozen=True)
class WBCGains:
    """Feedback gains and task weights of the controller (natural frequencies in rad/s)."""

    root_freq: float = 8.0
    joint_freq: float = 12.0
    foot_freq: float = 10.0  #: Cartesian tasks' feedback (swing feet, orientations; a task may give its own)
    damping_ratio: float = 1.0
    w_root: float = 10.0
    w_joint: float = 1.0
    w_foot: float = 30.0
    w_target: float = 30.0
    mu: float = 0.7
    contact_damping: float = 20.0
    contact_stiffness: float = 100.0
    force_reg: float = 1e-4
    com_freq: float = 6.0
    cop_margin: float = 0.01
    angmom_damping: float = 2.0
    moment_scale: float = 0.1
    moment_from_tasks: bool = True
    joint_qp: bool = True
    w_com: float = 100.0
    w_angmom: float = 0.0
    torque_limit_passes: int = 3
    w_torque_limit: float = 1e5


def frame_gradient(x: np.ndarray) -> np.ndarray:
    """``np.gradient(x, axis=0)`` for two frames or more (central differences, one-sided at the ends), with
    the same results and without its general machinery (a tenth of a track's set-up on short clips)."""
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    out[1:-1] = (x[2:] - x[:-2]) / 2.0
    out[0] = (x[1] - x[0]) / 1.0
    out[-1] = (x[-1] - x[-2]) / 1.0
    return out


class ReferenceBodies:
    """Reference positions, velocities and accelerations of chosen bodies, from the reference's FK."""

    def __init__(self, positions: np.ndarray, fps: float, smooth_frames: float = 1.2, edge: str = "replicate"):
        from physmodpo_core.tracking import gaussian_smooth

        p = gaussian_smooth(np.asarray(positions, dtype=np.float64), smooth_frames, edge)
        self.fps = fps
        self.pos = p
        self.vel = frame_gradient(p) * fps if len(p) > 1 else np.zeros_like(p)
        self.acc = frame_gradient(self.vel) * fps if len(p) > 1 else np.zeros_like(p)
        self._stack = np.stack([self.pos, self.vel, self.acc], 1)  # (T, 3, ...)
        self._at = TimeCache()  # t -> interpolated (3, ...)
        self._compiled = self._stack.ndim == 3  # (T, 3, k): interpolated by bodies_at_kernel

    def at(self, t: float):
        """(pos, vel, acc) at time ``t`` seconds, linearly interpolated (clamped to the clip); fresh arrays."""
        out = self.rows_at(t).copy()
        return out[0], out[1], out[2]

    def rows_at(self, t: float) -> np.ndarray:
        """(3, ...) pos, vel and acc at time ``t``, as :meth:`at`, but the kept array itself: read, not changed."""
        hit = self._at.get(t)
        if hit is None:
            if self._compiled:
                return self._at.put(t, bodies_at_kernel(self._stack, float(t), float(self.fps)))
            i0, w = interpolation_point(t, self.fps, self._stack.shape[0])
            hit = self._at.put(t, (1 - w) * self._stack[i0] + w * self._stack[i0 + 1] if w else self._stack[i0])
        return hit


class CompiledReference(Reference):
    """:class:`~physmodpo_core.tracking.Reference` whose interpolation is compiled
    (:func:`~physmodpo_plugins.trackers._wbc_kernels.reference_at_kernel`): the same values, a
    fifth of the cost (the controller asks for a new time at every control step); its velocities
    come from ``mj_differentiatePos`` called in a compiled loop
    (:func:`~physmodpo_plugins.trackers._wbc_kernels.central_velocities_mj`)."""

    @staticmethod
    def _velocities(model, q: np.ndarray, dt: float) -> np.ndarray:
        fn = model_functions(model)
        if fn is None or not q.flags.c_contiguous:
            return Reference._velocities(model, q, dt)
        return central_velocities_mj(fn, model._address, q, float(dt), int(model.nv))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        hit = self._at.get(t)
        if hit is None:
            hit = self._at.put(t, reference_at_kernel(self.qpos, self.qvel, self.qacc, float(t), self.fps))
        return hit[0].copy(), hit[1].copy(), hit[2].copy()


def _full_inertia(mj, model, data, out: np.ndarray) -> None:
    """Dense joint-space inertia into ``out`` (MuJoCo 4 takes the data; MuJoCo 3 its qM)."""
    try:
        mj.mj_fullM(model, data, out)
    except TypeError:
        mj.mj_fullM(model, out, data.qM)


def bounded_qp(H: np.ndarray, g: np.ndarray, passive: np.ndarray | None = None, max_iter: int = 0):
    """``argmin 0.5 x'Hx + g'x`` over ``x >= 0`` for a positive definite ``H`` (primal active set).

    The Lawson-Hanson iteration on the quadratic itself, started from ``passive`` (the variables
    expected to be positive, e.g. the previous control step's): a good guess takes one or two
    small solves instead of one per positive variable. Returns ``(x, passive)``; the solution is
    unique, so the start changes only the path (agrees with scipy's ``nnls`` to rounding).
    Compiled: :func:`~physmodpo_plugins.trackers._wbc_kernels.bounded_qp_kernel`.
    """
    n = len(g)
    start = np.ones(n, bool) if passive is None or len(passive) != n else np.asarray(passive, bool)
    return bounded_qp_kernel(np.ascontiguousarray(H, dtype=np.float64), np.ascontiguousarray(g, dtype=np.float64),
                             start, int(max_iter or 3 * n + 10))


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix."""
    return quat_to_axis_angle(matrix_to_quat(r))


class Contacts:
    """The points the body may push on, as arrays: ``bodies`` (n,) body ids, ``points`` (n, 3) world
    positions, ``heights`` (n,) how far each is above the floor (brought down onto it).

    Iterates as ``(body, point, height)`` tuples; :meth:`WholeBodyController.solve` also takes a
    list of such tuples (``height`` optional).
    """

    __slots__ = ("bodies", "points", "heights")

    def __init__(self, bodies, points, heights=None):
        self.bodies = np.asarray(bodies, dtype=np.int64).reshape(-1)
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.heights = np.zeros(len(self.bodies)) if heights is None else np.asarray(heights, dtype=np.float64)

    @classmethod
    def from_arrays(cls, bodies: np.ndarray, points: np.ndarray, heights: np.ndarray) -> "Contacts":
        """Contacts from arrays already of the stored kinds ((n,) int64, (n, 3) and (n,) float64), kept as they are."""
        out = cls.__new__(cls)
        out.bodies, out.points, out.heights = bodies, points, heights
        return out

    @classmethod
    def of(cls, contacts) -> "Contacts":
        """``contacts`` as :class:`Contacts` (a list of ``(body, point[, height])`` tuples, or already one)."""
        if isinstance(contacts, cls):
            return contacts
        contacts = list(contacts)
        return cls([c[0] for c in contacts], np.array([c[1] for c in contacts]).reshape(-1, 3),
                   [c[2] if len(c) > 2 else 0.0 for c in contacts])

    def __len__(self) -> int:
        return len(self.bodies)

    def __iter__(self):
        return zip(self.bodies.tolist(), self.points, self.heights.tolist())


class PointTasks:
    """Cartesian position tasks as arrays: ``bodies`` (n,) int64, target ``pos``, ``vel``, ``acc`` (n, 3)
    and ``weight`` (n,). Iterates as the ``(body, pos, vel, acc, weight)`` tuples
    :meth:`WholeBodyController.solve` also takes as a list."""

    __slots__ = ("bodies", "pos", "vel", "acc", "weight")

    def __init__(self, bodies, pos, vel, acc, weight):
        self.bodies = np.asarray(bodies, dtype=np.int64).reshape(-1)
        self.pos, self.vel, self.acc = (np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in (pos, vel, acc))
        self.weight = np.asarray(weight, dtype=np.float64).reshape(-1)

    @classmethod
    def from_arrays(cls, bodies: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray,
                    weight: np.ndarray) -> "PointTasks":
        """Tasks from arrays already of the stored kinds ((n,) int64, (n, 3) and (n,) float64), kept as they are."""
        out = cls.__new__(cls)
        out.bodies, out.pos, out.vel, out.acc, out.weight = bodies, pos, vel, acc, weight
        return out

    def __len__(self) -> int:
        return len(self.bodies)

    def __iter__(self):
        return zip(self.bodies.tolist(), self.pos, self.vel, self.acc, self.weight.tolist())


class WholeBodyController:
    """Computes joint torques for one control step; see the module docstring.

    Args:
        embodiment: supplies feet, sole points, torque limits and the qpos layout.
        model: the compiled MuJoCo model used for dynamics (its actuators drive qvel[6:]).
        gains: :class:`WBCGains`.
    """

    def __init__(self, embodiment, model, gains: WBCGains):
        import mujoco

        self.mj = mujoco
        self.embodiment, self.model = embodiment, model
        self.g = gains
        self.nv = model.nv
        self.feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, embodiment.body_of_joint.get(f, f)
                                       if hasattr(embodiment, "body_of_joint") else f) for f in embodiment.feet]
        self.sole = [np.asarray(embodiment.sole_points[f], dtype=np.float64) for f in embodiment.feet]
        self.tau_max = np.asarray(embodiment.torque_limits, dtype=np.float64)
        # actuator k drives dof act_dof[k]
        self.act_dof = np.array([model.jnt_dofadr[model.actuator_trnid[k, 0]] for k in range(model.nu)], np.int64)
        self.act_qpos = np.array([model.jnt_qposadr[model.actuator_trnid[k, 0]] for k in range(model.nu)], np.int64)
        mu = gains.mu
        basis = []
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            d = np.array([mu * sx, mu * sy, 1.0])
            basis.append(d / np.linalg.norm(d))
        self.pyramid = np.ascontiguousarray(np.array(basis).T)  # (3, 4); C order, as the kernels are compiled for
        self.jacp = np.zeros((3, self.nv))
        self.jacr = np.zeros((3, self.nv))
        self.jdp = np.zeros((3, self.nv))
        self.jdr = np.zeros((3, self.nv))
        self.M = np.zeros((self.nv, self.nv))
        kj = gains.joint_freq
        self.kp_j, self.kd_j = kj ** 2, 2 * gains.damping_ratio * kj
        kr = gains.root_freq
        self.kp_r, self.kd_r = kr ** 2, 2 * gains.damping_ratio * kr
        kf = gains.foot_freq
        self.kp_f, self.kd_f = kf ** 2, 2 * gains.damping_ratio * kf
        kc = gains.com_freq
        self.kp_c, self.kd_c = kc ** 2, 2 * gains.damping_ratio * kc
        self.mass = float(model.body_subtreemass[1])
        self.w_diag = np.r_[np.full(6, gains.w_root), np.full(self.nv - 6, gains.w_joint)]
        self._qtmp, self._qrel = np.zeros(4), np.zeros(4)
        self._rel, self._err = np.zeros(9), np.zeros(3)
        self._warm: dict = {}
        self._no_rows = np.zeros((0, self.nv))  # no Cartesian tasks
        self._no_mom = np.zeros((3, 0))  # no angular-momentum task
        self._no_warm = np.zeros(0, bool)  # no active set to start from
        self._row_layouts: dict = {}  # contact bodies -> (bodies in order, slot per point, Jacobian buffers)
        # MuJoCo's C functions for the compiled kernels that call them (None: the same calls through the
        # Python bindings, with the same results)
        self._fn = model_functions(model)
        self._m = model._address if self._fn is not None else 0
        # the joint QP's step in one compiled call (joint_qp_mj) where it has no angular-momentum task
        scalars = {"kp_r": self.kp_r, "kd_r": self.kd_r, "kp_j": self.kp_j, "kd_j": self.kd_j,
                   "contact_damping": gains.contact_damping, "contact_stiffness": gains.contact_stiffness,
                   "constraint_reg": CONSTRAINT_REG, "kp_c": self.kp_c, "kd_c": self.kd_c, "mass": self.mass,
                   "w_com": gains.w_com, "force_reg": gains.force_reg, "w_torque_limit": gains.w_torque_limit,
                   "torque_limit_passes": int(gains.torque_limit_passes), "kp_f": self.kp_f, "kd_f": self.kd_f,
                   "w_angmom": gains.w_angmom, "angmom_damping": gains.angmom_damping}
        self._qp_gains = np.array([float(scalars[k]) for k in JOINT_QP_GAINS])
        self._fused = self._fn is not None

    def reset(self) -> None:
        """Forgets the warm starts of earlier steps: the controller then behaves as a new one (what it keeps
        besides, the contact-row layouts, only saves work)."""
        self._warm = {}

    # ------------------------------------------------------------------ pieces
    def sole_world(self, data, k: int) -> np.ndarray:
        b = self.feet[k]
        return data.xpos[b] + self.sole[k] @ data.xmat[b].reshape(3, 3).T

    def _body_jac(self, data, body: int, point: np.ndarray, rot: bool):
        mj = self.mj
        mj.mj_jac(self.model, data, self.jacp, self.jacr if rot else None, point, body)
        mj.mj_jacDot(self.model, data, self.jdp, self.jdr if rot else None, point, body)
        if rot:
            return np.vstack([self.jacp, self.jacr]), np.vstack([self.jdp, self.jdr]) @ data.qvel
        return self.jacp.copy(), self.jdp @ data.qvel

    def _com_feedback(self, data, com_ref):
        """The simulated centre of mass, its velocity, and the desired CoM acceleration (reference + PD)."""
        if self._fn is not None:
            return com_feedback_mj(self._fn, self._m, data._address, data.subtree_com, data.qvel, com_ref[0],
                                   com_ref[1], com_ref[2], float(self.kp_c), float(self.kd_c))
        c = data.subtree_com[1].copy()
        self.mj.mj_jacSubtreeCom(self.model, data, self.jacp, 1)
        cd = self.jacp @ data.qvel
        pos, vel, acc = com_ref[0], com_ref[1], com_ref[2]
        return c, cd, acc + self.kp_c * (pos - c) + self.kd_c * (vel - cd)

    def _centroidal_forces(self, data, G_cols, contacts, com_ref, desired_wrench=None):
        """Contact forces that move the centre of mass as a balance law says.

        The desired CoM acceleration is PD feedback towards the reference CoM plus its
        acceleration; the centre of pressure it implies (linear inverted pendulum) is clamped
        into the support polygon of the contact points and the horizontal force into the
        friction cone, so the force is always one the feet can give; the angular momentum
        about the CoM follows the reference's (its rate plus feedback). Friction-pyramid
        coefficients realise that wrench as well as they can (NNLS).
        Returns ``(beta, residual)``.
        """
        c, cd, a_c = self._com_feedback(data, com_ref)
        ang_ref, ang_rate_ref = com_ref[3], com_ref[4]
        g = 9.81
        a_c[2] = max(a_c[2], -0.8 * g)
        pts = contacts.points
        height = max(c[2] - pts[:, 2].mean(), 0.2)
        cop = c[:2] - height / (g + a_c[2]) * a_c[:2]
        cop_clamped = clamp_to_polygon(cop, pts[:, :2], self.g.cop_margin)
        a_c[:2] = (g + a_c[2]) / height * (c[:2] - cop_clamped)
        horiz = np.linalg.norm(a_c[:2])
        lim = 0.8 * self.g.mu * (g + a_c[2])
        if horiz > lim:
            a_c[:2] *= lim / horiz
        force = self.mass * (a_c + np.array([0.0, 0.0, g]))
        if desired_wrench is not None:
            # the moment about the CoM that the desired accelerations need (free-joint rows:
            # world force at the root origin, torque in the root frame)
            R = data.xmat[1].reshape(3, 3)
            f_o, t_o = desired_wrench[:3], R @ desired_wrench[3:6]
            torque = t_o + np.cross(data.xpos[1] - c, f_o)
        else:
            self.mj.mj_subtreeVel(self.model, data)  # the angular momentum about the centre of mass
            L = data.subtree_angmom[1]
            torque = ang_rate_ref + self.g.angmom_damping * (ang_ref - L)
        # rows: total force, moment about the CoM; columns: the pyramid edges of every contact
        d = self.pyramid.T  # (4, 3) world force directions
        r = pts - c  # (n, 3)
        moments = np.cross(r[:, None, :], d[None, :, :])  # (n, 4, 3)
        A = np.vstack([np.tile(self.pyramid, len(pts)), moments.reshape(-1, 3).T])  # (6, 4n)
        Wm = np.diag([1.0, 1.0, 1.0, 1.0 / self.g.moment_scale, 1.0 / self.g.moment_scale, 1.0 / self.g.moment_scale])
        target = np.r_[force, torque]
        n = A.shape[1]
        beta, _ = nnls(np.vstack([Wm @ A, np.sqrt(self.g.force_reg) * np.eye(n)]),
                       np.r_[Wm @ target, np.zeros(n)], maxiter=300)
        return beta, float(np.linalg.norm(A @ beta - target))

    def desired_qacc(self, data, q_ref, v_ref, a_ref) -> np.ndarray:
        """PD + feedforward accelerations in qvel coordinates.

        The root's orientation error is ``log(q^-1 q_ref)`` in the root frame (MuJoCo's
        ``mju_subQuat``), the same as the world-frame rotation vector of ``R_ref R^T`` expressed
        in the root frame; the reference's angular velocity and acceleration (root frame of the
        reference) are turned into the current root frame by ``R^T R_ref``.
        """
        if self._fn is not None:
            return desired_qacc_mj(self._fn, data.qpos, data.qvel, q_ref, v_ref, a_ref, float(self.kp_r),
                                   float(self.kd_r), float(self.kp_j), float(self.kd_j))
        mj = self.mj
        q = data.qpos
        quat_ref = q_ref[3:7] / np.sqrt(q_ref[3:7] @ q_ref[3:7])
        mj.mju_negQuat(self._qtmp, q[3:7])
        mj.mju_mulQuat(self._qrel, self._qtmp, quat_ref)  # q^-1 q_ref: the reference root in the root frame
        mj.mju_quat2Mat(self._rel, self._qrel)
        mj.mju_subQuat(self._err, quat_ref, q[3:7])
        return desired_qacc_kernel(q, data.qvel, q_ref, v_ref, a_ref, self._rel.reshape(3, 3), self._err,
                                   float(self.kp_r), float(self.kd_r), float(self.kp_j), float(self.kd_j))

    def _kkt(self, H, E):
        """KKT matrix of min 0.5 x'Hx - g'x subject to E x = e."""
        nv = self.nv
        n_eq = E.shape[0]
        K = np.zeros((nv + n_eq, nv + n_eq))
        K[:nv, :nv] = H
        K[:nv, nv:] = E.T
        K[nv:, :nv] = E
        K[nv:, nv:] = -CONSTRAINT_REG * np.eye(n_eq)  # redundant or incompatible rows: least squares
        return K

    def _joint_qp(self, data, M, h, a_des, W, U, g_extra, Jc, bc, contacts, com_ref):
        """Accelerations and contact forces chosen together.

        For given friction-pyramid coefficients ``beta`` the accelerations are the solution of the
        equality-constrained tracking problem (tracking cost under the root's equations of motion
        and the no-slip contacts), affine in ``beta``; substituting gives a quadratic cost in
        ``beta`` alone, to which the balance task (centre-of-mass acceleration, itself affine in
        ``beta``: ``m a = sum f + m g``) is added; ``beta >= 0`` (a bound-constrained QP,
        :func:`bounded_qp`).

        The tracking Hessian is ``diag(W) + U'U`` (``U``: the Cartesian tasks' rows, each
        Jacobian times the square root of its weight), inverted through the Woodbury identity.
        The equality-constrained problem ``min 0.5 x'Hx - g'x, E x - e = -r lambda`` is solved by
        its Schur complement rather than the full KKT matrix: ``S = E H^-1 E' + r I`` is only
        (6 + 3 contacts) square, and the forces enter ``e`` through the six root rows only, so
        ``beta`` maps to accelerations through six columns of ``S^-1``. (The same solution as the
        KKT solve, :meth:`_joint_qp_kkt`, to rounding.) The algebra is compiled
        (:mod:`~physmodpo_plugins.trackers._wbc_kernels`).
        """
        ok, q0, Q, Hb, gb = schur_stage(M, h, a_des, np.ascontiguousarray(W, dtype=np.float64), U, g_extra, Jc, bc,
                                        self.pyramid, CONSTRAINT_REG)
        if not ok:
            return self._joint_qp_kkt(data, M, h, a_des, W, U, g_extra, Jc, bc, contacts, com_ref)
        return self._nnls_stage(data, M, h, Hb, gb, q0, Q, Jc, contacts, com_ref)

    def _joint_qp_kkt(self, data, M, h, a_des, W, U, g_extra, Jc, bc, contacts, com_ref):
        """:meth:`_joint_qp` through the full KKT matrix (the fallback where a factorisation fails)."""
        nv = self.nv
        G = self._pyramid_columns(Jc)
        E = np.vstack([M[:6], Jc])
        Hq = np.diag(W) + U.T @ U
        gq = W * a_des + g_extra
        K = self._kkt(Hq, E)
        rhs = np.zeros((nv + E.shape[0], 1 + G.shape[1]))
        rhs[:nv, 0] = gq
        rhs[nv:, 0] = np.r_[-h[:6], bc]
        rhs[nv:nv + 6, 1:] = G[:6]
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        q0, Q = sol[:nv, 0], sol[:nv, 1:]
        return self._nnls_stage(data, M, h, Q.T @ Hq @ Q, Q.T @ (Hq @ q0 - gq), q0, Q, Jc, contacts, com_ref)

    def _nnls_stage(self, data, M, h, Hb, gb, q0, Q, Jc, contacts, com_ref):
        """Adds the balance task to the cost in ``beta`` and solves it over ``beta >= 0``.

        With ``torque_limit_passes`` > 0, joints whose torque comes out beyond its limit get a
        stiff quadratic penalty pulling it back to the limit and the QP is solved again (at most
        that many times): the forces are then chosen so that the torques can be applied, instead
        of being clipped afterwards. (Compiled: :func:`~physmodpo_plugins.trackers._wbc_kernels.force_stage`.)
        """
        c, cd, a_c = self._com_feedback(data, com_ref)
        ang_ref, ang_rate_ref = com_ref[3], com_ref[4]
        target = a_c.copy()
        target[2] += 9.81
        if self.g.w_angmom > 0:
            pts = contacts.points
            d = self.pyramid.T
            mom = np.cross((pts - c)[:, None, :], d[None, :, :]).reshape(-1, 3).T / self.mass  # (3, nb)
            self.mj.mj_subtreeVel(self.model, data)  # the angular momentum about the centre of mass
            L = data.subtree_angmom[1]
            t_des = (ang_rate_ref + self.g.angmom_damping * (ang_ref - L)) / self.mass
        else:
            mom, t_des = self._no_mom, np.zeros(3)
        key, warm = self._warm_start(data, contacts)
        qacc, gen_f, residual, passive = force_stage(
            M, h, np.ascontiguousarray(Hb), np.ascontiguousarray(gb), np.ascontiguousarray(q0),
            np.ascontiguousarray(Q), Jc, self.pyramid, self.mass, target, float(self.g.w_com),
            np.ascontiguousarray(mom), t_des, float(self.g.w_angmom), float(self.g.force_reg),
            warm, self.act_dof, self.tau_max, int(self.g.torque_limit_passes), float(self.g.w_torque_limit))
        self._warm[id(data)] = (key, passive)
        return qacc, gen_f, residual

    def _warm_start(self, data, contacts):
        """``(key, active set)``: the contact set's key (as :meth:`_layout` keys it) and the force QP's
        active set to start from, the previous step's on the same contacts, kept per simulation state
        (so that lookahead rollouts do not change the main loop's path); store the new one as
        ``self._warm[id(data)] = (key, passive)``: one per state, its latest contact set's."""
        key = contacts.bodies.tobytes()
        kept = self._warm.get(id(data))
        return key, (kept[1] if kept is not None and kept[0] == key else self._no_warm)

    def _two_stage(self, data, M, h, a_des, W, U, g_extra, Jc, bc, contacts, com_ref):
        """Contact forces first (balance law or root wrench), then the accelerations under them."""
        nv = self.nv
        G_cols = [self._pyramid_columns(Jc)] if len(Jc) else []
        # stage 1: contact forces
        if G_cols and com_ref is not None:
            G = np.hstack(G_cols)
            beta, residual = self._centroidal_forces(data, G_cols, contacts, com_ref,
                                                     M[:6] @ a_des + h[:6] if self.g.moment_from_tasks else None)
            gen_f = G @ beta
        elif G_cols:
            G = np.hstack(G_cols)
            wrench = M[:6] @ a_des + h[:6]
            A = np.vstack([G[:6], np.sqrt(self.g.force_reg) * np.eye(G.shape[1])])
            beta, _ = nnls(A, np.r_[wrench, np.zeros(G.shape[1])], maxiter=200)
            gen_f = G @ beta
            residual = float(np.linalg.norm(gen_f[:6] - wrench))
        else:
            G, gen_f = None, np.zeros(nv)
            residual = float(np.linalg.norm(M[:6] @ a_des + h[:6]))

        # stage 2: accelerations closest to the desired ones under dynamics and contact constraints
        E = np.vstack([M[:6], Jc])
        e = np.r_[gen_f[:6] - h[:6], bc]
        H = np.diag(W) + U.T @ U
        g = W * a_des + g_extra
        K = self._kkt(H, E)
        try:
            sol = np.linalg.solve(K, np.r_[g, e])
            qacc = sol[:nv]
        except np.linalg.LinAlgError:
            qacc = a_des
        return qacc, gen_f, residual, G

    def _pyramid_columns(self, Jc: np.ndarray) -> np.ndarray:
        """(nv, 4 nc) generalised forces of the friction-pyramid edges of every contact."""
        return edge_columns(Jc, self.pyramid, self.nv)

    def _layout(self, contacts, key: bytes | None = None):
        """``(bodies in order, slot of each point's body, Jacobian buffers, the bodies as int64)`` of a
        contact set, kept per set of contact bodies (``key``: their bytes, where already at hand)."""
        bodies = contacts.bodies
        key = bodies.tobytes() if key is None else key
        layout = self._row_layouts.get(key)
        if layout is None:
            order = list(dict.fromkeys(bodies.tolist()))  # each body once, in order of appearance
            slot = {b: i for i, b in enumerate(order)}
            k = np.array([slot[b] for b in bodies.tolist()], dtype=np.int64)
            layout = self._row_layouts[key] = (order, k, np.empty((4, len(order), 3, self.nv)),
                                               np.array(order, dtype=np.int64))
        return layout

    def _contact_rows(self, data, contacts):
        """(3 nc, nv) point Jacobians of the contacts and (3 nc,) the right-hand side of their no-slip rows.

        One rotational and translational Jacobian (and its derivative) per body, at its origin;
        a point ``p`` fixed on the body has ``J_p = J_o - [p - o]x J_r`` and bias acceleration
        ``Jdot_o v + (Jdot_r v) x r + w x (w x r)`` (far cheaper than a MuJoCo call per point).
        """
        mj, model = self.mj, self.model
        contacts = Contacts.of(contacts)
        order, k, jac, order_ids = self._layout(contacts)
        if self._fn is not None:
            return contact_rows_mj(self._fn, self._m, data._address, order_ids, data.xpos, k, contacts.points,
                                   data.qvel, contacts.heights, float(self.g.contact_damping),
                                   float(self.g.contact_stiffness))
        JP, JR, JDP, JDR = jac
        for i, b in enumerate(order):
            mj.mj_jac(model, data, JP[i], JR[i], data.xpos[b], b)
            mj.mj_jacDot(model, data, JDP[i], JDR[i], data.xpos[b], b)
        return contact_rows_kernel(JP, JR, JDP, JDR, data.xpos[order], k, contacts.points, data.qvel,
                                   contacts.heights, float(self.g.contact_damping), float(self.g.contact_stiffness))

    def solve(self, data, q_ref, v_ref, a_ref, contacts, cart_tasks=(), joint_weight=None, com_ref=None,
              orient_tasks=()):
        """One control step. ``data`` must be up to date (mj_forward at the current state).

        Args:
            contacts: :class:`Contacts`, or (body_id, world point[, height above the floor]) of each
                contact the body may push on; a point with a positive height is accelerated down
                onto the floor.
            cart_tasks: (body_id, pos, vel, acc, weight[, feedback frequency, rad/s]) position targets
                (without a frequency, the feet's).
            orient_tasks: (body_id, world rotation (3, 3), world angular velocity, weight) targets.
            joint_weight: optional (nv,) weights replacing the default task weighting.
            com_ref: optional (pos, vel, acc, angular momentum, its rate) of the reference's centre
                of mass; with it the contact forces come from a balance law (see
                :meth:`_centroidal_forces`).

        Returns:
            ``(tau (nu,), qacc (nv,), info dict)``.
        """
        mj, model, nv = self.mj, self.model, self.nv
        contacts = Contacts.of(contacts)
        _full_inertia(mj, model, data, self.M)
        M = self.M
        h = data.qfrc_bias - data.qfrc_passive
        W = self.w_diag if joint_weight is None else joint_weight
        joint = bool(contacts) and com_ref is not None and self.g.joint_qp
        rows = None  # (U, g_extra) of the tasks, computed here unless the compiled step computes them
        if joint and self._fused:
            in_kernel = isinstance(cart_tasks, PointTasks) and not orient_tasks
            if not in_kernel:
                rows = self._task_rows(data, cart_tasks, orient_tasks)
            out = self._joint_qp_step(data, M, h, q_ref, v_ref, a_ref, W, contacts, com_ref,
                                      cart_tasks if in_kernel else None, rows)
            if out is not None:
                tau, qacc, gen_f, residual, saturation = out
                return tau, qacc, {"wrench_residual": residual, "n_contacts": len(contacts),
                                   "torque_saturation": saturation, "contact_force_z": float(gen_f[2])}
        U, g_extra = self._task_rows(data, cart_tasks, orient_tasks) if rows is None else rows
        a_des = self.desired_qacc(data, q_ref, v_ref, a_ref)
        # contact points: no-slip (zero acceleration) constraints and friction-pyramid forces
        if contacts:
            Jc, bc = self._contact_rows(data, contacts)
        else:
            Jc, bc = np.zeros((0, nv)), np.zeros(0)
        if joint:
            qacc, gen_f, residual = self._joint_qp(data, M, h, a_des, W, U, g_extra, Jc, bc, contacts, com_ref)
            G = True
        else:
            qacc, gen_f, residual, G = self._two_stage(data, M, h, a_des, W, U, g_extra, Jc, bc,
                                                       contacts, com_ref)
        tau, saturation = torques_kernel(M, np.ascontiguousarray(qacc), h, np.ascontiguousarray(gen_f), self.act_dof,
                                         self.tau_max)
        info = {"wrench_residual": residual, "n_contacts": len(contacts), "torque_saturation": float(saturation),
                "contact_force_z": float(gen_f[2]) if G is not None else 0.0}
        return tau, qacc, info

    def _task_rows(self, data, cart_tasks, orient_tasks):
        """``(U, g_extra)``: each task's Jacobian times the square root of its weight (the tracking Hessian's
        ``U'U``) and the tasks' gradient term."""
        nv = self.nv
        rows = []
        g_extra = np.zeros(nv)
        for task in cart_tasks:
            body, pos, vel, acc, weight = task[:5]
            # a sixth entry is the task's own feedback frequency (rad/s), else the feet's
            kp, kd = (self.kp_f, self.kd_f) if len(task) < 6 else (task[5] ** 2, 2 * self.g.damping_ratio * task[5])
            J, jdv = self._body_jac(data, body, data.xpos[body], rot=False)
            r = acc + kp * (pos - data.xpos[body]) + kd * (vel - J @ data.qvel) - jdv
            rows.append(np.sqrt(weight) * J)
            g_extra += weight * J.T @ r
        for body, rot, omega, weight in orient_tasks:
            J6, jdv6 = self._body_jac(data, body, data.xpos[body], rot=True)
            Jr, jdvr = J6[3:], jdv6[3:]
            R = data.xmat[body].reshape(3, 3)
            r = self.kp_f * _rotvec(rot @ R.T) + self.kd_f * (omega - Jr @ data.qvel) - jdvr
            rows.append(np.sqrt(weight) * Jr)
            g_extra += weight * Jr.T @ r
        return (np.concatenate(rows) if rows else self._no_rows), g_extra

    def _joint_qp_step(self, data, M, h, q_ref, v_ref, a_ref, W, contacts, com_ref, tasks=None, rows=None):
        """:meth:`solve`'s joint-QP path in one compiled call: with ``tasks`` (:class:`PointTasks`) the call
        computes their rows too (:func:`joint_qp_tasks_mj`), else it takes ``rows``, the tasks' ``(U,
        g_extra)`` (:func:`joint_qp_mj`). Returns ``(tau, qacc, gen_f, residual, saturation)``, or None
        where the Schur stage failed (then the step-by-step path runs)."""
        key, warm = self._warm_start(data, contacts)
        layout = self._layout(contacts, key)
        W = np.ascontiguousarray(W, dtype=np.float64)
        if tasks is not None:
            t = tasks
            ok, tau, qacc, gen_f, residual, passive, saturation = joint_qp_tasks_mj(
                self._fn, self._m, data._address, data.qpos, data.qvel, data.xpos, data.subtree_com,
                data.subtree_angmom, M, h, q_ref, v_ref, a_ref, W, t.bodies, t.pos, t.vel, t.acc, t.weight, layout[3],
                layout[1], contacts.points, contacts.heights, com_ref[0], com_ref[1], com_ref[2], com_ref[3],
                com_ref[4], self.pyramid, warm, self.act_dof, self.tau_max, self._qp_gains)
        else:
            U, g_extra = rows
            ok, tau, qacc, gen_f, residual, passive, saturation = joint_qp_mj(
                self._fn, self._m, data._address, data.qpos, data.qvel, data.xpos, data.subtree_com,
                data.subtree_angmom, M, h, q_ref, v_ref, a_ref, W, U, g_extra, layout[3], layout[1], contacts.points,
                contacts.heights, com_ref[0], com_ref[1], com_ref[2], com_ref[3], com_ref[4], self.pyramid, warm,
                self.act_dof, self.tau_max, self._qp_gains)
        if not ok:
            return None
        self._warm[id(data)] = (key, passive)
        return tau, qacc, gen_f, residual, saturation
