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
   exactly, the root's equations of motion and the contact constraints are a KKT solve,
   affine in ``beta``; substituted into the tracking cost, plus a balance task on the
   centre-of-mass acceleration (``m a = sum f + m g``, also affine in ``beta``), this gives a
   small QP in ``beta >= 0`` alone (non-negative least squares). The body is never pushed by
   anything but the floor, and the centre of pressure stays in the support polygon by
   construction. (``joint_qp=False``: the older two-stage law, forces first from a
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

from physmodpo_core.rotations import matrix_to_quat, quat_to_axis_angle, quat_to_matrix

__all__ = ["WBCGains", "WholeBodyController", "ReferenceBodies", "CONSTRAINT_REG"]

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
    foot_freq: float = 10.0
    target_freq: float = 8.0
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


class ReferenceBodies:
    """Reference positions, velocities and accelerations of chosen bodies, from the reference's FK."""

    def __init__(self, positions: np.ndarray, fps: float, smooth_frames: float = 1.2):
        from physmodpo_core.tracking import gaussian_smooth

        p = gaussian_smooth(np.asarray(positions, dtype=np.float64), smooth_frames)
        self.fps = fps
        self.pos = p
        self.vel = np.gradient(p, axis=0) * fps if len(p) > 1 else np.zeros_like(p)
        self.acc = np.gradient(self.vel, axis=0) * fps if len(p) > 1 else np.zeros_like(p)

    def at(self, t: float):
        u = float(np.clip(t * self.fps, 0.0, len(self.pos) - 1))
        i0 = int(np.floor(u))
        i1 = min(i0 + 1, len(self.pos) - 1)
        w = u - i0
        return tuple((1 - w) * a[i0] + w * a[i1] for a in (self.pos, self.vel, self.acc))


def _full_inertia(mj, model, data, out: np.ndarray) -> None:
    """Dense joint-space inertia into ``out`` (MuJoCo 4 takes the data; MuJoCo 3 its qM)."""
    try:
        mj.mj_fullM(model, data, out)
    except TypeError:
        mj.mj_fullM(model, out, data.qM)


def _clamp_to_polygon(p: np.ndarray, pts: np.ndarray, margin: float) -> np.ndarray:
    """The point of the convex hull of ``pts`` (shrunk by ``margin`` towards its centroid) nearest ``p``."""
    centre = pts.mean(axis=0)
    if len(pts) == 1:
        return pts[0].copy()
    # convex hull (monotone chain)
    order = np.lexsort((pts[:, 1], pts[:, 0]))
    P = pts[order]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for q in P:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], q) <= 0:
            lower.pop()
        lower.append(q)
    for q in P[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], q) <= 0:
            upper.pop()
        upper.append(q)
    hull = np.array(lower[:-1] + upper[:-1])
    # shrink towards the centroid
    span = np.linalg.norm(hull - centre, axis=1, keepdims=True)
    hull = centre + (hull - centre) * np.maximum(span - margin, 0.25 * span) / np.maximum(span, 1e-9)
    if len(hull) < 3:
        a, b = hull[0], hull[-1]
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        return a + t * ab
    inside = all(cross(hull[i], hull[(i + 1) % len(hull)], p) >= 0 for i in range(len(hull)))
    if inside:
        return p.copy()
    best, best_d = None, np.inf
    for i in range(len(hull)):
        a, b = hull[i], hull[(i + 1) % len(hull)]
        ab = b - a
        t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
        q = a + t * ab
        d = np.linalg.norm(p - q)
        if d < best_d:
            best, best_d = q, d
    return best


def _rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix."""
    return quat_to_axis_angle(matrix_to_quat(r))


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
        self.model = model
        self.g = gains
        self.nv = model.nv
        self.feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, embodiment.body_of_joint.get(f, f)
                                       if hasattr(embodiment, "body_of_joint") else f) for f in embodiment.feet]
        self.sole = [np.asarray(embodiment.sole_points[f], dtype=np.float64) for f in embodiment.feet]
        self.tau_max = np.asarray(embodiment.torque_limits, dtype=np.float64)
        # actuator k drives dof act_dof[k]
        self.act_dof = np.array([model.jnt_dofadr[model.actuator_trnid[k, 0]] for k in range(model.nu)])
        self.act_qpos = np.array([model.jnt_qposadr[model.actuator_trnid[k, 0]] for k in range(model.nu)])
        mu = gains.mu
        basis = []
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            d = np.array([mu * sx, mu * sy, 1.0])
            basis.append(d / np.linalg.norm(d))
        self.pyramid = np.array(basis).T  # (3, 4)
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
        kt = gains.target_freq
        self.kp_t, self.kd_t = kt ** 2, 2 * gains.damping_ratio * kt
        self.w_diag = np.r_[np.full(6, gains.w_root), np.full(self.nv - 6, gains.w_joint)]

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
        self.mj.mj_subtreeVel(self.model, data)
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
        pts = np.array([c[1] for c in contacts])
        height = max(c[2] - pts[:, 2].mean(), 0.2)
        cop = c[:2] - height / (g + a_c[2]) * a_c[:2]
        cop_clamped = _clamp_to_polygon(cop, pts[:, :2], self.g.cop_margin)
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
        """PD + feedforward accelerations in qvel coordinates."""
        q, v = data.qpos, data.qvel
        a = np.empty(self.nv)
        R = quat_to_matrix(q[3:7])
        R_ref = quat_to_matrix(q_ref[3:7])
        a[:3] = a_ref[:3] + self.kp_r * (q_ref[:3] - q[:3]) + self.kd_r * (v_ref[:3] - v[:3])
        w_world = R @ v[3:6]
        w_ref_world = R_ref @ v_ref[3:6]
        alpha = R_ref @ a_ref[3:6] + self.kp_r * _rotvec(R_ref @ R.T) + self.kd_r * (w_ref_world - w_world)
        a[3:6] = R.T @ alpha
        a[6:] = a_ref[6:] + self.kp_j * (q_ref[7:] - q[7:]) + self.kd_j * (v_ref[6:] - v[6:])
        return a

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

    def _joint_qp(self, data, M, h, a_des, W, H_extra, g_extra, G_cols, eq_J, eq_b, contacts, com_ref):
        """Accelerations and contact forces chosen together.

        For given friction-pyramid coefficients ``beta`` the accelerations are the KKT solution
        (tracking cost under the root's equations of motion and the no-slip contacts), affine in
        ``beta``; substituting gives a quadratic cost in ``beta`` alone, to which the balance task
        (centre-of-mass acceleration, itself affine in ``beta``: ``m a = sum f + m g``) is added;
        ``beta >= 0`` (a bound-constrained QP, solved as non-negative least squares).
        """
        nv = self.nv
        G = np.hstack(G_cols)  # (nv, nb)
        nb = G.shape[1]
        E = np.vstack([M[:6]] + eq_J)
        e0 = np.r_[-h[:6], *eq_b]
        Hq = np.diag(W) + H_extra
        gq = W * a_des + g_extra
        K = self._kkt(Hq, E)
        rhs = np.zeros((nv + E.shape[0], 1 + nb))
        rhs[:nv, 0] = gq
        rhs[nv:, 0] = e0
        rhs[nv:nv + 6, 1:] = G[:6]
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        q0, Q = sol[:nv, 0], sol[:nv, 1:]
        # tracking cost 0.5 qacc' Hq qacc - gq' qacc with qacc = q0 + Q beta
        HQ = Hq @ Q
        Hb = Q.T @ HQ
        gb = Q.T @ (Hq @ q0 - gq)
        # balance: centre-of-mass acceleration from the contact forces
        c, cd, a_c = self._com_feedback(data, com_ref)
        ang_ref, ang_rate_ref = com_ref[3], com_ref[4]
        P = np.tile(self.pyramid, len(contacts)) / self.mass  # (3, nb): a_com = P beta - g
        target = a_c + np.array([0.0, 0.0, 9.81])
        w = self.g.w_com
        Hb += w * P.T @ P
        gb -= w * P.T @ target
        if self.g.w_angmom > 0:
            pts = np.array([ct[1] for ct in contacts])
            d = self.pyramid.T
            mom = np.cross((pts - c)[:, None, :], d[None, :, :]).reshape(-1, 3).T / self.mass  # (3, nb)
            L = data.subtree_angmom[1]
            t_des = (ang_rate_ref + self.g.angmom_damping * (ang_ref - L)) / self.mass
            Hb += self.g.w_angmom * mom.T @ mom
            gb -= self.g.w_angmom * mom.T @ t_des
        Hb += self.g.force_reg * np.eye(nb) / self.mass ** 2
        # solved for beta / mass (accelerations, order 1) so that the tolerances mean the same for any body
        m = self.mass
        Hs = (0.5 * m * m) * (Hb + Hb.T)
        gs = m * gb
        # min 0.5 x'Hx + g'x over x >= 0 as the non-negative least squares ||L'x + L^-1 g||, H = L L'
        # (scipy's NNLS: exact active set, bitwise deterministic; proxsuite's results were not
        # reproducible across calls to the last bits)
        try:
            L = np.linalg.cholesky(Hs + 1e-9 * np.trace(Hs) / nb * np.eye(nb))
            x, _ = nnls(L.T, -np.linalg.solve(L, gs), maxiter=20 * nb)
        except (np.linalg.LinAlgError, RuntimeError):
            x = np.zeros(nb)
        beta = m * x
        if not np.all(np.isfinite(beta)):
            beta = np.zeros(nb)
        qacc = q0 + Q @ beta
        gen_f = G @ beta
        residual = float(np.linalg.norm(self.mass * (P @ beta - target)))
        return qacc, gen_f, residual

    def _two_stage(self, data, M, h, a_des, W, H_extra, g_extra, G_cols, eq_J, eq_b, contacts, com_ref):
        """Contact forces first (balance law or root wrench), then the accelerations under them."""
        nv = self.nv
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
        E = np.vstack([M[:6]] + eq_J)
        e = np.r_[gen_f[:6] - h[:6], *eq_b] if eq_b else gen_f[:6] - h[:6]
        H = np.diag(W) + H_extra
        g = W * a_des + g_extra
        K = self._kkt(H, E)
        try:
            sol = np.linalg.solve(K, np.r_[g, e])
            qacc = sol[:nv]
        except np.linalg.LinAlgError:
            qacc = a_des
        return qacc, gen_f, residual, G

    def solve(self, data, q_ref, v_ref, a_ref, contacts, cart_tasks=(), joint_weight=None, com_ref=None,
              orient_tasks=()):
        """One control step. ``data`` must be up to date (mj_forward at the current state).

        Args:
            contacts: (body_id, world point[, height above the floor]) of each contact the body may
                push on; a point with a positive height is accelerated down onto the floor.
            cart_tasks: (body_id, pos, vel, acc, weight) position targets.
            orient_tasks: (body_id, world rotation (3, 3), world angular velocity, weight) targets.
            joint_weight: optional (nv,) weights replacing the default task weighting.
            com_ref: optional (pos, vel, acc, angular momentum, its rate) of the reference's centre
                of mass; with it the contact forces come from a balance law (see
                :meth:`_centroidal_forces`).

        Returns:
            ``(tau (nu,), qacc (nv,), info dict)``.
        """
        mj, model, nv = self.mj, self.model, self.nv
        _full_inertia(mj, model, data, self.M)
        M = self.M
        h = data.qfrc_bias - data.qfrc_passive
        a_des = self.desired_qacc(data, q_ref, v_ref, a_ref)
        W = self.w_diag if joint_weight is None else joint_weight

        # contact points: no-slip (zero acceleration) constraints and friction-pyramid forces
        G_cols, eq_J, eq_b = [], [], []
        for c in contacts:
            b, p = c[0], c[1]
            J, jdv = self._body_jac(data, b, p, rot=False)
            eq_J.append(J)
            rhs = -jdv - self.g.contact_damping * (J @ data.qvel)
            if len(c) > 2 and c[2] > 0:  # a sole point above the floor: brought down onto it
                rhs[2] -= self.g.contact_stiffness * c[2]
            eq_b.append(rhs)
            G_cols.append(J.T @ self.pyramid)  # (nv, 4)
        H_extra = np.zeros((nv, nv))
        g_extra = np.zeros(nv)
        for body, pos, vel, acc, weight in cart_tasks:
            J, jdv = self._body_jac(data, body, data.xpos[body], rot=False)
            r = acc + self.kp_f * (pos - data.xpos[body]) + self.kd_f * (vel - J @ data.qvel) - jdv
            H_extra += weight * J.T @ J
            g_extra += weight * J.T @ r
        for body, rot, omega, weight in orient_tasks:
            J6, jdv6 = self._body_jac(data, body, data.xpos[body], rot=True)
            Jr, jdvr = J6[3:], jdv6[3:]
            R = data.xmat[body].reshape(3, 3)
            r = self.kp_f * _rotvec(rot @ R.T) + self.kd_f * (omega - Jr @ data.qvel) - jdvr
            H_extra += weight * Jr.T @ Jr
            g_extra += weight * Jr.T @ r

        if G_cols and com_ref is not None and self.g.joint_qp:
            qacc, gen_f, residual = self._joint_qp(data, M, h, a_des, W, H_extra, g_extra, G_cols, eq_J, eq_b,
                                                   contacts, com_ref)
            G = True
        else:
            qacc, gen_f, residual, G = self._two_stage(data, M, h, a_des, W, H_extra, g_extra, G_cols, eq_J, eq_b,
                                                       contacts, com_ref)
        tau_full = M @ qacc + h - gen_f
        tau = np.clip(tau_full[self.act_dof], -self.tau_max, self.tau_max)
        info = {"wrench_residual": residual, "n_contacts": len(contacts),
                "torque_saturation": float(np.max(np.abs(tau_full[self.act_dof]) / self.tau_max)),
                "contact_force_z": float(gen_f[2]) if G is not None else 0.0}
        return tau, qacc, info
