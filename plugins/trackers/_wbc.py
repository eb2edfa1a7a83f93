"""A whole-body controller on the embodiment's MuJoCo model, shared by the MuJoCo and PyBullet trackers.

At each control step, from the current state and the reference at that time:

1. **desired accelerations**: PD feedback plus the reference's own acceleration, for the
   root (position and orientation, world frame), every hinge, and Cartesian tasks on the
   swing feet (and, in masked mode, on the controlled bodies);
2. **contact forces**: the root's six equations of motion say which wrench the planted feet
   must provide; non-negative friction-pyramid coefficients at each planted foot's sole
   corners (friction coefficient ``mu``) that best give it (NNLS) — the body is never pushed
   by anything but the floor;
3. **consistent accelerations**: the weighted least-squares accelerations closest to the
   desired ones that satisfy, exactly, the root's equations of motion under those forces and
   zero acceleration of every planted foot (hard contact constraints, KKT solve). Tracking is
   thereby subordinate to contacts and balance;
4. **torques**: inverse dynamics of those accelerations on the actuated rows, clipped to the
   torque limits.

Between control steps the torque is held and a low-level joint PD (run inside the simulator
at physics rate) corrects deviations from the trajectory the controller predicted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physmodpo_core.rotations import matrix_to_quat, quat_to_axis_angle, quat_to_matrix

__all__ = ["WBCGains", "WholeBodyController", "ReferenceBodies"]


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
    force_reg: float = 1e-4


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

    def solve(self, data, q_ref, v_ref, a_ref, contacts, cart_tasks=(), joint_weight=None):
        """One control step. ``data`` must be up to date (mj_forward at the current state).

        Args:
            contacts: (body_id, world point) of each contact the body may push on.
            cart_tasks: (body_id, pos, vel, acc, weight) position targets.
            joint_weight: optional (nv,) weights replacing the default task weighting.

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
        for b, p in contacts:
            J, jdv = self._body_jac(data, b, p, rot=False)
            eq_J.append(J)
            eq_b.append(-jdv - self.g.contact_damping * (J @ data.qvel))
            G_cols.append(J.T @ self.pyramid)  # (nv, 4)
        H_extra = np.zeros((nv, nv))
        g_extra = np.zeros(nv)
        for body, pos, vel, acc, weight in cart_tasks:
            J, jdv = self._body_jac(data, body, data.xpos[body], rot=False)
            r = acc + self.kp_f * (pos - data.xpos[body]) + self.kd_f * (vel - J @ data.qvel) - jdv
            H_extra += weight * J.T @ J
            g_extra += weight * J.T @ r

        # stage 1: contact forces giving the root wrench of the desired motion
        wrench = M[:6] @ a_des + h[:6]
        if G_cols:
            G = np.hstack(G_cols)
            from scipy.optimize import nnls

            A = np.vstack([G[:6], np.sqrt(self.g.force_reg) * np.eye(G.shape[1])])
            rhs = np.r_[wrench, np.zeros(G.shape[1])]
            beta, _ = nnls(A, rhs, maxiter=200)
            gen_f = G @ beta
        else:
            G, beta, gen_f = None, np.zeros(0), np.zeros(nv)
        residual = float(np.linalg.norm(gen_f[:6] - wrench))

        # stage 2: accelerations closest to the desired ones under dynamics and contact constraints
        E = np.vstack([M[:6]] + eq_J)
        e = np.r_[gen_f[:6] - h[:6], *eq_b] if eq_b else gen_f[:6] - h[:6]
        H = np.diag(W) + H_extra
        g = W * a_des + g_extra
        n_eq = E.shape[0]
        K = np.zeros((nv + n_eq, nv + n_eq))
        K[:nv, :nv] = H
        K[:nv, nv:] = E.T
        K[nv:, :nv] = E
        K[nv:, nv:] = -1e-8 * np.eye(n_eq)  # regularised: redundant constraints stay solvable
        try:
            sol = np.linalg.solve(K, np.r_[g, e])
            qacc = sol[:nv]
        except np.linalg.LinAlgError:
            qacc = a_des
        tau_full = M @ qacc + h - gen_f
        tau = np.clip(tau_full[self.act_dof], -self.tau_max, self.tau_max)
        info = {"wrench_residual": residual, "n_contacts": len(contacts),
                "torque_saturation": float(np.max(np.abs(tau_full[self.act_dof]) / self.tau_max)),
                "contact_force_z": float(gen_f[2]) if G is not None else 0.0}
        return tau, qacc, info
