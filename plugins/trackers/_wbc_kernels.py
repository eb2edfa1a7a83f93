"""Compiled (numba) numerical core of the whole-body controller and its episode loop.

The controller's QP is small (tens of variables) and solved at every control step, so in
NumPy its cost was mostly the interpreter's: about a hundred array calls per step, each
costing more than its arithmetic. These kernels do the same algebra in compiled loops and
BLAS products: the joint QP (:func:`schur_stage`, :func:`force_stage`, :func:`bounded_qp_kernel`),
the contact rows, the sole contacts, the desired accelerations and the actuators' predicted
ctrl. The ``*_mj`` kernels also call MuJoCo's own C functions (Jacobians, quaternion algebra,
centre-of-mass quantities) directly, by their addresses in the library the ``mujoco`` module
loaded (:func:`mujoco_functions`), instead of each call crossing from Python into the bindings:
the same functions on the same data, so the same results. :class:`~physmodpo_plugins.trackers._wbc.WholeBodyController` documents the method; the
tests hold the kernels to the dense KKT solve, to scipy's NNLS and to MuJoCo's point Jacobians.

Compiled on first use and cached next to this file (``cache=True``): ``scripts/setup.sh``
compiles them once (:func:`warm_up`, about 25 s), later processes load them in a fraction of
a second. Every kernel is compiled for one set of argument types (float64 C-order arrays,
int64 indices); the callers convert to those, so that no call compiles a second version.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from physmodpo_core.tracking import DIVERGENCE_ROOT, DIVERGENCE_SPEED  # compiled in as constants

__all__ = ["bounded_qp_kernel", "schur_stage", "force_stage", "edge_columns", "contact_rows_kernel",
           "predicted_ctrl_kernel", "desired_qacc_kernel", "sole_contacts_kernel", "frame_check_kernel", "warm_up",
           "MJ_FUNCTIONS", "mujoco_functions", "model_functions", "desired_qacc_mj", "contact_rows_mj", "com_feedback_mj", "centroidal_mj",
           "torques_kernel", "state_ctrl_kernel", "floor_contacts_kernel", "joint_qp_mj", "JOINT_QP_GAINS", "point_task_rows_mj",
           "joint_qp_tasks_mj", "interpolation_kernel", "reference_at_kernel", "bodies_at_kernel",
           "central_velocities_mj", "clamp_to_polygon_kernel"]


# ---------------------------------------------------------------------------------------------- MuJoCo's C functions
#: the MuJoCo C functions the ``*_mj`` kernels call, in the order of :func:`mujoco_functions`'s addresses, with
#: their arguments: ``p`` a pointer, ``i`` a C int
MJ_FUNCTIONS = (("mj_jac", "pppppi"), ("mj_jacDot", "pppppi"), ("mju_negQuat", "pp"), ("mju_mulQuat", "ppp"),
                ("mju_quat2Mat", "pp"), ("mju_subQuat", "ppp"), ("mj_jacSubtreeCom", "pppi"), ("mj_kinematics", "pp"),
                ("mj_comPos", "pp"), ("mj_comVel", "pp"), ("mj_subtreeVel", "pp"), ("mj_differentiatePos", "ppdpp"))
(_JAC, _JACDOT, _NEGQUAT, _MULQUAT, _QUAT2MAT, _SUBQUAT, _JACSUBTREECOM, _KINEMATICS, _COMPOS, _COMVEL,
 _SUBTREEVEL, _DIFFERENTIATEPOS) = range(len(MJ_FUNCTIONS))
_FUNCTIONS: list = []  # the addresses, found once per process


def mujoco_functions():
    """(len(MJ_FUNCTIONS),) int64 addresses of MuJoCo's C functions in the library the ``mujoco`` module
    itself loaded, or None where that library is not found (the callers then make the same calls
    through the Python bindings, with the same results: the same C functions on the same data).

    The kernels that take them call MuJoCo directly, so that a control step does not cross
    between Python and C a dozen times; each of those crossings cost more than the call.
    """
    if not _FUNCTIONS:
        _FUNCTIONS.append(_find_functions())
    return _FUNCTIONS[0]


def model_functions(model):
    """:func:`mujoco_functions` for the kernels that take ``model``'s address (``model._address``), or None
    where either is missing (the callers then go through the Python bindings)."""
    return mujoco_functions() if hasattr(model, "_address") else None


def _find_functions():
    import ctypes
    import glob
    import os

    import mujoco

    here = os.path.dirname(mujoco.__file__)
    names = [p for pat in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
             for p in sorted(glob.glob(os.path.join(here, pat)))]
    if not names:
        return None
    try:
        lib = ctypes.CDLL(names[0])
        lib.mj_version.restype = ctypes.c_int
        if lib.mj_version() != mujoco.mj_version():  # another build than the bindings': its structs may differ
            return None
        return np.array([ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name, _ in MJ_FUNCTIONS],
                        dtype=np.int64)
    except (OSError, AttributeError):
        return None


def _c_caller(spec: str):
    """An intrinsic ``call(address, (arg, ...))`` that calls the void C function at ``address`` (an
    integer) with arguments each a pointer (``p``: an address, such as ``a.ctypes.data``), a C int
    (``i``) or a double (``d``, a float), as ``spec`` lists them."""

    @intrinsic
    def call(typingctx, address, args):
        if not isinstance(address, types.Integer) or not isinstance(args, types.BaseTuple) or len(args) != len(spec):
            return None
        if any(isinstance(a, types.Float) != (c == "d") for a, c in zip(args, spec)):
            return None

        def codegen(context, builder, signature, llargs):
            ptr = ir.IntType(8).as_pointer()
            kinds = {"p": ptr, "i": ir.IntType(32), "d": ir.DoubleType()}
            fnty = ir.FunctionType(ir.VoidType(), [kinds[c] for c in spec])
            fn = builder.inttoptr(llargs[0], fnty.as_pointer())
            values = []
            for i, c in enumerate(spec):
                v = builder.extract_value(llargs[1], i)
                if c == "d":
                    values.append(v)
                elif c == "p":
                    values.append(builder.inttoptr(v, ptr))
                elif v.type.width > 32:
                    values.append(builder.trunc(v, ir.IntType(32)))
                else:
                    values.append(builder.sext(v, ir.IntType(32)) if v.type.width < 32 else v)
            builder.call(fn, values)
            return context.get_dummy_value()

        return types.void(address, args), codegen

    return call


_call_pppppi = _c_caller("pppppi")
_call_pp = _c_caller("pp")
_call_ppp = _c_caller("ppp")
_call_pppi = _c_caller("pppi")
_call_ppdpp = _c_caller("ppdpp")


@njit(cache=True, error_model="numpy")
def _cholesky(A, n):
    """Lower Cholesky factor of the leading ``n x n`` block of ``A`` (ok flag, factor)."""
    L = np.zeros((n, n))
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False, L
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True, L


@njit(cache=True, error_model="numpy")
def _chol_solve(L, B):
    """``(L L')^-1 B`` for a lower factor ``L`` and a matrix ``B`` (n, r)."""
    n, r = B.shape
    X = B.copy()
    for i in range(n):
        for k in range(i):
            lik = L[i, k]
            if lik != 0.0:
                for c in range(r):
                    X[i, c] -= lik * X[k, c]
        d = L[i, i]
        for c in range(r):
            X[i, c] /= d
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            lki = L[k, i]
            if lki != 0.0:
                for c in range(r):
                    X[i, c] -= lki * X[k, c]
        d = L[i, i]
        for c in range(r):
            X[i, c] /= d
    return X


@njit(cache=True, error_model="numpy")
def _sub_solve(H, g, idx):
    """``-H[idx, idx]^-1 g[idx]`` (ok flag, solution)."""
    m = len(idx)
    A = np.empty((m, m))
    b = np.empty((m, 1))
    for a in range(m):
        for c in range(m):
            A[a, c] = H[idx[a], idx[c]]
        b[a, 0] = -g[idx[a]]
    ok, L = _cholesky(A, m)
    if not ok:
        return False, np.zeros(m)
    return True, _chol_solve(L, b)[:, 0]


@njit(cache=True, error_model="numpy")
def bounded_qp_kernel(H, g, passive, max_iter):
    """``argmin 0.5 x'Hx + g'x`` over ``x >= 0`` (primal active set started from ``passive``);
    see :func:`~physmodpo_plugins.trackers._wbc.bounded_qp`. Returns ``(x, passive)``.

    Exact and bitwise deterministic (proxsuite's results were not reproducible across calls to
    the last bits; pooled and serial tracking must give identical results)."""
    n = len(g)
    x = np.zeros(n)
    P = passive.copy()
    idx = np.flatnonzero(P)
    ok, z = _sub_solve(H, g, idx)
    if not ok:  # no solution on the guessed set: start from the empty one
        P[:] = False
        idx = np.flatnonzero(P)
        z = np.zeros(0)
    elif not np.all(z > 0):
        for a in range(len(idx)):
            x[idx[a]] = max(z[a], 0.0)
        P = x > 0
        idx = np.flatnonzero(P)
        ok, z = _sub_solve(H, g, idx)
        if not ok:
            return np.zeros(n), np.zeros(n, np.bool_)
    tol = 1e-11 * (1.0 + np.abs(g).max())
    for _ in range(max_iter):
        if np.all(z > 0):
            x[:] = 0.0
            for a in range(len(idx)):
                x[idx[a]] = z[a]
            grad = H @ x + g
            j, best = -1, np.inf
            for i in range(n):
                if not P[i] and grad[i] < best:
                    j, best = i, grad[i]
            if j < 0 or best >= -tol:
                break
            P[j] = True
        else:
            # move from x towards z until the first variable reaches zero; drop it (and any other at zero)
            alpha = np.inf
            for a in range(len(idx)):
                if z[a] <= 0:
                    xp = x[idx[a]]
                    alpha = min(alpha, xp / (xp - z[a]))
            for a in range(len(idx)):
                i = idx[a]
                xp = x[i]
                x[i] = xp + alpha * (z[a] - xp)
                if x[i] <= 1e-14 or (z[a] <= 0 and xp / max(xp - z[a], 1e-300) <= alpha):
                    x[i] = 0.0
                    P[i] = False
        idx = np.flatnonzero(P)
        ok, z = _sub_solve(H, g, idx)
        if not ok:
            break
    return x, P


@njit(cache=True, error_model="numpy")
def schur_stage(M, h, a_des, W, U, g_extra, Jc, bc, pyramid, reg):
    """Accelerations affine in the friction-pyramid coefficients: ``qacc = q0 + Q beta``, and the
    tracking cost ``0.5 beta' Hb beta + gb' beta`` (constant dropped).

    The tracking Hessian is ``diag(W) + U'U`` (``U``: the Cartesian tasks' weighted Jacobian
    rows, possibly none), inverted through the Woodbury identity; the equality constraints
    (root equations of motion, no-slip contacts) by their Schur complement ``E H^-1 E' + reg I``.
    Returns ``(ok, q0, Q, Hb, gb)``; ``ok`` is False where a factorisation failed.
    """
    nv = M.shape[0]
    nc = Jc.shape[0] // 3
    nb = 4 * nc
    m_eq = 6 + 3 * nc
    E = np.empty((m_eq, nv))
    E[:6] = M[:6]
    E[6:] = Jc
    e0 = np.empty(m_eq)
    e0[:6] = -h[:6]
    e0[6:] = bc
    gq = W * a_des + g_extra
    # [Y u] = H^-1 [E' gq]: the diagonal part, then the Woodbury correction for the task rows
    winv = 1.0 / W
    sol = np.empty((nv, m_eq + 1))
    for i in range(nv):
        for j in range(m_eq):
            sol[i, j] = E[j, i] * winv[i]
        sol[i, m_eq] = gq[i] * winv[i]
    k = U.shape[0]
    if k:
        UD = U * winv.reshape(1, nv)  # U D^-1
        C = UD @ U.T
        for i in range(k):
            C[i, i] += 1.0
        ok, Lc = _cholesky(C, k)
        if not ok:
            return False, np.zeros(nv), np.zeros((nv, nb)), np.zeros((nb, nb)), np.zeros(nb)
        sol = sol - UD.T @ _chol_solve(Lc, U @ sol)
    Y = np.ascontiguousarray(sol[:, :m_eq])
    u = np.ascontiguousarray(sol[:, m_eq])
    S = E @ Y
    for i in range(m_eq):
        S[i, i] += reg
    ok, Ls = _cholesky(S, m_eq)
    if not ok:
        return False, np.zeros(nv), np.zeros((nv, nb)), np.zeros((nb, nb)), np.zeros(nb)
    rhs_s = np.zeros((m_eq, 7))
    rhs_s[:, 0] = E @ u - e0
    for i in range(6):
        rhs_s[i, 1 + i] = 1.0
    sol_s = _chol_solve(Ls, rhs_s)
    lam0 = np.ascontiguousarray(sol_s[:, 0])
    S6 = np.ascontiguousarray(sol_s[:, 1:])  # the first six columns of S^-1
    q0 = u - Y @ lam0
    Z = Y @ S6  # (nv, 6): accelerations per unit root wrench from the contacts
    G6 = edge_columns(Jc, pyramid, 6)  # root wrench per unit pyramid coefficient
    # the tracking cost in beta: with E Y = S - reg I and S S6 = [I6; 0],
    # S6' E Y S6 = S6[:6]' - reg S6' S6 and E Y lam0 = (E u - e0) - reg lam0
    ZHZ = np.ascontiguousarray(S6[:6, :].T) - reg * (S6.T @ S6)
    Hb = G6.T @ (ZHZ @ G6)
    gb = -(G6.T @ (S6.T @ (rhs_s[:, 0] - reg * lam0)))
    return True, q0, Z @ G6, Hb, gb


@njit(cache=True, error_model="numpy")
def edge_columns(Jc, pyramid, n):
    """(n, 4 nc) the first ``n`` generalised-force rows of each contact's friction-pyramid edges
    (``J_c' pyramid`` per contact; ``n = 6``: the root wrench, ``n = nv``: all of them)."""
    nc = Jc.shape[0] // 3
    G = np.empty((n, 4 * nc))
    for c in range(nc):
        for r in range(n):
            for e in range(4):
                G[r, 4 * c + e] = (Jc[3 * c, r] * pyramid[0, e] + Jc[3 * c + 1, r] * pyramid[1, e]
                                   + Jc[3 * c + 2, r] * pyramid[2, e])
    return G


@njit(cache=True, error_model="numpy")
def _pyramid_forces(pyramid, beta, nc):
    """(3 nc,) world contact forces of the pyramid coefficients ``beta``."""
    f = np.zeros(3 * nc)
    for c in range(nc):
        for i in range(3):
            s = 0.0
            for e in range(4):
                s += pyramid[i, e] * beta[4 * c + e]
            f[3 * c + i] = s
    return f


@njit(cache=True, error_model="numpy")
def force_stage(M, h, Hb, gb, q0, Q, Jc, pyramid, mass, target, w_com, mom, t_des, w_angmom, force_reg,
                warm, act, lim, passes, w_limit):
    """The balance task added to the cost in ``beta``, the bounded QP over ``beta >= 0``, and the
    torque-limit re-solves; see :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController._nnls_stage`.

    ``target``: desired total contact force over the mass (CoM acceleration plus gravity);
    ``mom`` (3, nb) and ``t_des`` (3,): the angular-momentum task (used when ``w_angmom > 0``).
    Returns ``(qacc, gen_f, residual, passive)``.
    """
    nc = Jc.shape[0] // 3
    nb = 4 * nc
    nv = M.shape[0]
    # the balance task: total contact force over the mass P beta, P = [pyramid ... pyramid] / mass,
    # so P'P and P'target repeat one 4 x 4 block and one 4-vector over the contacts
    pp = (pyramid.T @ pyramid) / (mass * mass)
    pt = (pyramid.T @ target) / mass
    Hb = Hb.copy()
    gb = gb.copy()
    for a in range(nb):
        gb[a] -= w_com * pt[a % 4]
        for b in range(nb):
            Hb[a, b] += w_com * pp[a % 4, b % 4]
    if w_angmom > 0:
        Hb = Hb + w_angmom * (mom.T @ mom)
        gb = gb - w_angmom * (mom.T @ t_des)
    # solved for beta / mass (accelerations, order 1) so that the tolerances mean the same for any body
    m = mass
    Hs = (0.5 * m * m) * (Hb + Hb.T)
    gs = m * gb
    tr = 0.0
    for i in range(nb):
        tr += Hs[i, i]
    for i in range(nb):
        Hs[i, i] += force_reg + 1e-9 * (tr + nb * force_reg) / nb
    start = warm.copy() if len(warm) == nb else np.ones(nb, np.bool_)
    x, passive = bounded_qp_kernel(Hs, gs, start, 3 * nb + 10)
    beta = m * x
    qacc = q0 + Q @ beta
    forces = _pyramid_forces(pyramid, beta, nc)
    gen_f = Jc.T @ forces
    if passes > 0:
        # the torques of the solution; only where one exceeds its limit, the penalised re-solves
        tau_full = M @ qacc + h - gen_f
        over = False
        for i in range(len(act)):
            if abs(tau_full[act[i]]) >= (1.0 - 1e-6) * lim[i]:
                over = True
        if over:
            Ma = np.ascontiguousarray(M[act])
            tau0 = Ma @ q0 + h[act]
            T = m * (Ma @ Q - np.ascontiguousarray(edge_columns(Jc, pyramid, nv)[act]))
            held = np.zeros(len(act), np.bool_)
            tgt = np.zeros(len(act))
            Hs = Hs.copy()
            gs = gs.copy()
            for _ in range(passes):
                tau = tau0 + T @ x
                new = (np.abs(tau) > lim) & ~held
                if not new.any():
                    break
                held |= new
                rows_i = np.flatnonzero(new)
                rows = np.empty((len(rows_i), nb))
                dev = np.empty(len(rows_i))
                for a in range(len(rows_i)):
                    i = rows_i[a]
                    tgt[i] = np.sign(tau[i]) * lim[i] * 0.98
                    rows[a] = T[i] / lim[i]
                    dev[a] = (tau0[i] - tgt[i]) / lim[i]
                Hs += w_limit * (rows.T @ rows)
                gs += w_limit * (rows.T @ dev)
                x, passive = bounded_qp_kernel(Hs, gs, passive, 3 * nb + 10)
            beta = m * x
            qacc = q0 + Q @ beta
            forces = _pyramid_forces(pyramid, beta, nc)
            gen_f = Jc.T @ forces
    if not np.all(np.isfinite(beta)):
        qacc = q0.copy()
        forces = np.zeros(3 * nc)
        gen_f = np.zeros(nv)
    resid = forces.reshape(nc, 3).sum(0) / mass - target  # the total force's miss, over the mass
    residual = mass * np.sqrt(resid @ resid)
    return qacc, gen_f, residual, passive


@njit(cache=True, error_model="numpy")
def contact_rows_kernel(JP, JR, JDP, JDR, origins, k, pts, v, heights, damping, stiffness):
    """(3 n, nv) point Jacobians and (3 n,) no-slip right-hand sides of ``n`` contact points.

    Point ``i`` is fixed on body slot ``k[i]``, whose origin Jacobians (``JP``, ``JR``, each
    (bodies, 3, nv)) and their derivatives are given: ``J_p = J_o - [r]x J_r`` with
    ``r = p - o``, bias ``Jdot_o v + (Jdot_r v) x r + w x (w x r)``; the right-hand side is minus
    the bias, minus ``damping`` times the point's velocity and, for a point ``heights[i]`` above
    the floor, minus ``stiffness`` times that height on its vertical row.
    """
    n = len(k)
    nv = len(v)
    nbod = JP.shape[0]
    ap, ar, w = np.empty((nbod, 3)), np.empty((nbod, 3)), np.empty((nbod, 3))
    for b in range(nbod):
        ap[b] = JDP[b] @ v
        ar[b] = JDR[b] @ v
        w[b] = JR[b] @ v
    Jc = np.empty((3 * n, nv))
    rhs = np.empty(3 * n)
    for i in range(n):
        b = k[i]
        r0, r1, r2 = pts[i, 0] - origins[b, 0], pts[i, 1] - origins[b, 1], pts[i, 2] - origins[b, 2]
        jp, jr = JP[b], JR[b]
        for c in range(nv):
            Jc[3 * i, c] = jp[0, c] + r2 * jr[1, c] - r1 * jr[2, c]
            Jc[3 * i + 1, c] = jp[1, c] - r2 * jr[0, c] + r0 * jr[2, c]
            Jc[3 * i + 2, c] = jp[2, c] + r1 * jr[0, c] - r0 * jr[1, c]
        a0, a1, a2 = ar[b, 0], ar[b, 1], ar[b, 2]
        w0, w1, w2 = w[b, 0], w[b, 1], w[b, 2]
        wr = w0 * r0 + w1 * r1 + w2 * r2
        ww = w0 * w0 + w1 * w1 + w2 * w2
        bias0 = ap[b, 0] + (a1 * r2 - a2 * r1) + w0 * wr - r0 * ww
        bias1 = ap[b, 1] + (a2 * r0 - a0 * r2) + w1 * wr - r1 * ww
        bias2 = ap[b, 2] + (a0 * r1 - a1 * r0) + w2 * wr - r2 * ww
        vel = Jc[3 * i:3 * i + 3] @ v
        rhs[3 * i] = -bias0 - damping * vel[0]
        rhs[3 * i + 1] = -bias1 - damping * vel[1]
        rhs[3 * i + 2] = -bias2 - damping * vel[2]
        if heights[i] > 0:
            rhs[3 * i + 2] -= stiffness * heights[i]
    return Jc, rhs


@njit(cache=True, error_model="numpy")
def predicted_ctrl_kernel(q0, v0, tau, a, kp, kd, h, n_sub):
    """(n_sub, nu) actuator ctrl for each physics step of a control interval; see
    :meth:`~physmodpo_plugins.trackers.mujoco_wbc._Episode.predicted_ctrl`."""
    nu = len(q0)
    out = np.empty((n_sub, nu))
    for k in range(n_sub):
        s = h * k
        for j in range(nu):
            q_pred = q0[j] + v0[j] * s + 0.5 * a[j] * s * s
            v_next = v0[j] + a[j] * (s + h)
            out[k, j] = q_pred + (tau[j] + kd[j] * v_next) / kp[j]
    return out


@njit(cache=True, error_model="numpy")
def desired_qacc_kernel(q, v, q_ref, v_ref, a_ref, rel, err, kp_r, kd_r, kp_j, kd_j):
    """PD + feedforward accelerations in qvel coordinates, given the reference root's rotation in
    the root frame ``rel`` (3, 3) and the root's orientation error ``err`` (3,); see
    :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController.desired_qacc`."""
    nv = len(v)
    a = np.empty(nv)
    for i in range(3):
        a[i] = a_ref[i] + kp_r * (q_ref[i] - q[i]) + kd_r * (v_ref[i] - v[i])
    for i in range(3):
        ra = rel[i, 0] * a_ref[3] + rel[i, 1] * a_ref[4] + rel[i, 2] * a_ref[5]
        rv = rel[i, 0] * v_ref[3] + rel[i, 1] * v_ref[4] + rel[i, 2] * v_ref[5]
        a[3 + i] = ra + kp_r * err[i] + kd_r * (rv - v[3 + i])
    for i in range(6, nv):
        a[i] = a_ref[i] + kp_j * (q_ref[i + 1] - q[i + 1]) + kd_j * (v_ref[i] - v[i])
    return a


@njit(cache=True, error_model="numpy")
def desired_qacc_mj(fn, q, v, q_ref, v_ref, a_ref, kp_r, kd_r, kp_j, kd_j):
    """:func:`desired_qacc_kernel` with the root's relative rotation and orientation error from MuJoCo's
    quaternion functions, called directly (``fn``: :func:`mujoco_functions`); see
    :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController.desired_qacc`."""
    qr = q_ref[3:7]
    quat_ref = qr / np.sqrt(np.dot(qr, qr))
    inv, rel4, rel, err = np.empty(4), np.empty(4), np.empty(9), np.empty(3)
    root = q.ctypes.data + 3 * 8  # q[3:7]
    _call_pp(fn[_NEGQUAT], (inv.ctypes.data, root))
    _call_ppp(fn[_MULQUAT], (rel4.ctypes.data, inv.ctypes.data, quat_ref.ctypes.data))  # q^-1 q_ref
    _call_pp(fn[_QUAT2MAT], (rel.ctypes.data, rel4.ctypes.data))
    _call_ppp(fn[_SUBQUAT], (err.ctypes.data, quat_ref.ctypes.data, root))
    return desired_qacc_kernel(q, v, q_ref, v_ref, a_ref, rel.reshape(3, 3), err, kp_r, kd_r, kp_j, kd_j)


@njit(cache=True, error_model="numpy")
def contact_rows_mj(fn, m, d, order, xpos, k, pts, v, heights, damping, stiffness):
    """:func:`contact_rows_kernel` with each body's origin Jacobians (``mj_jac``, ``mj_jacDot`` at its
    origin, for the bodies ``order``) computed here; ``m``, ``d``: the addresses of the MuJoCo model and
    data, ``xpos`` the data's body positions."""
    nb, nv = len(order), len(v)
    JP, JR = np.empty((nb, 3, nv)), np.empty((nb, 3, nv))
    JDP, JDR = np.empty((nb, 3, nv)), np.empty((nb, 3, nv))
    origins = np.empty((nb, 3))
    for i in range(nb):
        b = order[i]
        if b < 0 or b >= xpos.shape[0]:  # MuJoCo would read past its arrays
            raise IndexError("contact body id out of range")
        point = xpos.ctypes.data + 3 * 8 * b  # xpos[b]
        _call_pppppi(fn[_JAC], (m, d, JP[i].ctypes.data, JR[i].ctypes.data, point, b))
        _call_pppppi(fn[_JACDOT], (m, d, JDP[i].ctypes.data, JDR[i].ctypes.data, point, b))
        origins[i] = xpos[b]
    return contact_rows_kernel(JP, JR, JDP, JDR, origins, k, pts, v, heights, damping, stiffness)


@njit(cache=True, error_model="numpy")
def com_feedback_mj(fn, m, d, subtree_com, qvel, pos, vel, acc, kp, kd):
    """The centre of mass (``subtree_com[1]``), its velocity (``mj_jacSubtreeCom`` times ``qvel``) and
    the desired CoM acceleration ``acc + kp (pos - c) + kd (vel - cd)``; see
    :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController._com_feedback`."""
    jacp = np.empty((3, len(qvel)))
    _call_pppi(fn[_JACSUBTREECOM], (m, d, jacp.ctypes.data, 1))
    c = subtree_com[1].copy()
    cd = np.dot(jacp, qvel)
    return c, cd, acc + kp * (pos - c) + kd * (vel - cd)


@njit(cache=True, error_model="numpy")
def centroidal_mj(fn, m, d, qpos_d, qvel_d, subtree_com, subtree_angmom, qpos, qvel):
    """(T, 3) centre of mass and (T, 3) angular momentum about it of the states ``qpos``, ``qvel``
    (T, nq), (T, nv): each state put into the data (its ``qpos``, ``qvel``), then ``mj_kinematics``,
    ``mj_comPos``, ``mj_comVel`` and ``mj_subtreeVel``; see
    :meth:`~physmodpo_plugins.trackers.mujoco_wbc._Episode._reference_centroidal`."""
    n = qpos.shape[0]
    com, ang = np.zeros((n, 3)), np.zeros((n, 3))
    for t in range(n):
        qpos_d[:] = qpos[t]
        qvel_d[:] = qvel[t]
        _call_pp(fn[_KINEMATICS], (m, d))
        _call_pp(fn[_COMPOS], (m, d))
        _call_pp(fn[_COMVEL], (m, d))  # subtree_angmom needs the bodies' velocities
        _call_pp(fn[_SUBTREEVEL], (m, d))
        com[t] = subtree_com[1]
        ang[t] = subtree_angmom[1]
    return com, ang


@njit(cache=True, error_model="numpy")
def angmom_rows(fn, m, d, subtree_angmom, pts, c, pyramid, mass, ang_ref, ang_rate_ref, damping):
    """``(mom (3, 4 nc), t_des (3,))`` of the angular-momentum task: each pyramid edge's moment about the
    centre of mass ``c`` at its contact point, and the desired rate ``ang_rate_ref + damping (ang_ref - L)``,
    both over the mass, ``L`` the body's angular momentum about its centre of mass (``mj_subtreeVel``);
    see :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController._nnls_stage`."""
    _call_pp(fn[_SUBTREEVEL], (m, d))
    nc = pts.shape[0]
    mom = np.empty((3, 4 * nc))
    for i in range(nc):
        r = pts[i] - c
        for e in range(4):
            dx, dy, dz = pyramid[0, e], pyramid[1, e], pyramid[2, e]
            mom[0, 4 * i + e] = (r[1] * dz - r[2] * dy) / mass
            mom[1, 4 * i + e] = (r[2] * dx - r[0] * dz) / mass
            mom[2, 4 * i + e] = (r[0] * dy - r[1] * dx) / mass
    return mom, (ang_rate_ref + damping * (ang_ref - subtree_angmom[1])) / mass


#: the scalars :func:`joint_qp_mj` takes, in the order of its ``gains`` array
JOINT_QP_GAINS = ("kp_r", "kd_r", "kp_j", "kd_j", "contact_damping", "contact_stiffness", "constraint_reg", "kp_c",
                  "kd_c", "mass", "w_com", "force_reg", "w_torque_limit", "torque_limit_passes", "kp_f", "kd_f",
                  "w_angmom", "angmom_damping")


@njit(cache=True, error_model="numpy")
def joint_qp_mj(fn, m, d, qpos, qvel, xpos, subtree_com, subtree_angmom, M, h, q_ref, v_ref, a_ref, W, U, g_extra,
                order, k, pts, heights, com_pos, com_vel, com_acc, ang_ref, ang_rate_ref, pyramid, warm, act, lim,
                gains):
    """A whole control step of the joint QP in one call: the desired accelerations
    (:func:`desired_qacc_mj`), the contact rows (:func:`contact_rows_mj`), the Schur stage, the
    centre-of-mass feedback (:func:`com_feedback_mj`), the angular-momentum task where ``w_angmom`` > 0
    (the contact forces' moment about the centre of mass towards ``ang_rate_ref`` plus damping of the
    momentum's error against ``ang_ref``), the force stage and the torques (:func:`torques_kernel`), the
    same functions on the same values as the controller's step by step
    (:meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController.solve`), so the same results.

    ``gains`` holds the scalars :data:`JOINT_QP_GAINS` names. Returns ``(ok, tau, qacc, gen_f, residual,
    passive, saturation)``; ``ok`` is False where the Schur stage's factorisation failed (the caller
    then takes the full KKT solve).
    """
    a_des = desired_qacc_mj(fn, qpos, qvel, q_ref, v_ref, a_ref, gains[0], gains[1], gains[2], gains[3])
    Jc, bc = contact_rows_mj(fn, m, d, order, xpos, k, pts, qvel, heights, gains[4], gains[5])
    ok, q0, Q, Hb, gb = schur_stage(M, h, a_des, W, U, g_extra, Jc, bc, pyramid, gains[6])
    if not ok:
        return False, np.zeros(len(act)), a_des, np.zeros(len(qvel)), 0.0, warm, 0.0
    c, cd, a_c = com_feedback_mj(fn, m, d, subtree_com, qvel, com_pos, com_vel, com_acc, gains[7], gains[8])
    target = a_c.copy()
    target[2] += 9.81
    mass, w_angmom = gains[9], gains[16]
    if w_angmom > 0:
        mom, t_des = angmom_rows(fn, m, d, subtree_angmom, pts, c, pyramid, mass, ang_ref, ang_rate_ref, gains[17])
    else:
        mom, t_des = np.zeros((3, 0)), np.zeros(3)
    qacc, gen_f, residual, passive = force_stage(M, h, Hb, gb, q0, Q, Jc, pyramid, mass, target, gains[10],
                                                 mom, t_des, w_angmom, gains[11], warm, act, lim,
                                                 int(gains[13]), gains[12])
    tau, saturation = torques_kernel(M, qacc, h, gen_f, act, lim)
    return True, tau, qacc, gen_f, residual, passive, saturation


@njit(cache=True, error_model="numpy")
def point_task_rows_mj(fn, m, d, xpos, qvel, bodies, pos, vel, acc, weight, kp, kd):
    """``(U, g)`` of Cartesian position tasks (body ``bodies[i]``'s origin to ``pos[i]``, ``vel[i]``,
    ``acc[i]``, weight ``weight[i]``): each task's Jacobian (``mj_jac``) times the square root of its
    weight, stacked, and the sum of ``weight J' r`` with ``r = acc + kp (pos - x) + kd (vel - J v) -
    Jdot v``; see :meth:`~physmodpo_plugins.trackers._wbc.WholeBodyController._task_rows`."""
    n, nv = len(bodies), len(qvel)
    U = np.empty((3 * n, nv))
    g = np.zeros(nv)
    jacp, jdp = np.empty((3, nv)), np.empty((3, nv))
    for i in range(n):
        b = bodies[i]
        if b < 0 or b >= xpos.shape[0]:  # MuJoCo would read past its arrays
            raise IndexError("task body id out of range")
        point = xpos.ctypes.data + 3 * 8 * b  # xpos[b]
        _call_pppppi(fn[_JAC], (m, d, jacp.ctypes.data, 0, point, b))
        _call_pppppi(fn[_JACDOT], (m, d, jdp.ctypes.data, 0, point, b))
        jdv = np.dot(jdp, qvel)
        r = acc[i] + kp * (pos[i] - xpos[b]) + kd * (vel[i] - np.dot(jacp, qvel)) - jdv
        U[3 * i:3 * i + 3] = np.sqrt(weight[i]) * jacp
        g += np.dot((weight[i] * jacp).T, r)
    return U, g


@njit(cache=True, error_model="numpy")
def joint_qp_tasks_mj(fn, m, d, qpos, qvel, xpos, subtree_com, subtree_angmom, M, h, q_ref, v_ref, a_ref, W,
                      task_bodies, task_pos, task_vel, task_acc, task_weight, order, k, pts, heights, com_pos, com_vel,
                      com_acc, ang_ref, ang_rate_ref, pyramid, warm, act, lim, gains):
    """:func:`joint_qp_mj` with the Cartesian position tasks' rows computed here (:func:`point_task_rows_mj`)."""
    U, g_extra = point_task_rows_mj(fn, m, d, xpos, qvel, task_bodies, task_pos, task_vel, task_acc, task_weight,
                                    gains[14], gains[15])
    return joint_qp_mj(fn, m, d, qpos, qvel, xpos, subtree_com, subtree_angmom, M, h, q_ref, v_ref, a_ref, W, U,
                       g_extra, order, k, pts, heights, com_pos, com_vel, com_acc, ang_ref, ang_rate_ref, pyramid, warm,
                       act, lim, gains)


@njit(cache=True, error_model="numpy")
def torques_kernel(M, qacc, h, gen_f, act, lim):
    """The actuated joints' torques ``(M qacc + h - gen_f)[act]`` clipped to ``lim``, and the largest
    share of its limit any of them asked for before the clip."""
    tau_act = (np.dot(M, qacc) + h - gen_f)[act]
    return np.minimum(np.maximum(tau_act, -lim), lim), np.max(np.abs(tau_act) / lim)


@njit(cache=True, error_model="numpy")
def state_ctrl_kernel(qpos, qvel, act_qpos, act_dof, tau, qacc, kp, kd, h, n_sub):
    """:func:`predicted_ctrl_kernel` from the full state: the actuated joints' positions ``qpos[act_qpos]``
    and velocities ``qvel[act_dof]``, and their predicted accelerations ``qacc[act_dof]``."""
    return predicted_ctrl_kernel(qpos[act_qpos], qvel[act_dof], tau, qacc[act_dof], kp, kd, h, n_sub)


@njit(cache=True, error_model="numpy")
def sole_contacts_kernel(xpos, xmat, feet, sole, planted, down, touch_distance, touching):
    """Sole corners of the planted feet that touch the floor, those marked ``down`` (F, P) (a foot
    with none marked: its lowest corner(s)); see
    :meth:`~physmodpo_plugins.trackers.mujoco_wbc._Episode._sole_contacts`.

    A planted foot touches when a corner is within ``touch_distance`` of the floor or ``touching``
    (F,) says so (MuJoCo's floor contacts, looked up by the caller). Returns ``(bodies, points,
    heights, undecided)``: ``undecided`` is True when a planted foot is above ``touch_distance``
    and ``touching`` was not given (all False); the caller looks it up and calls again.
    """
    nf, npt = sole.shape[0], sole.shape[1]
    pts = np.empty((nf, npt, 3))
    low = np.empty(nf)
    keep = np.zeros(nf, np.bool_)
    undecided = False
    for f in range(nf):
        b = feet[f]
        lo = np.inf
        for p in range(npt):
            for i in range(3):
                pts[f, p, i] = xpos[b, i] + (xmat[b, 3 * i] * sole[f, p, 0] + xmat[b, 3 * i + 1] * sole[f, p, 1]
                                             + xmat[b, 3 * i + 2] * sole[f, p, 2])
            lo = min(lo, pts[f, p, 2])
        low[f] = lo
        if planted[f]:
            if lo <= touch_distance or touching[f]:
                keep[f] = True
            elif not touching.any():
                undecided = True
    n = 0
    sel = np.zeros((nf, npt), np.bool_)
    for f in range(nf):
        if not keep[f]:
            continue
        some = False
        for p in range(npt):
            some = some or down[f, p]
        for p in range(npt):
            sel[f, p] = down[f, p] if some else pts[f, p, 2] <= low[f] + 1e-9
            if sel[f, p]:
                n += 1
    bodies = np.empty(n, np.int64)
    points = np.empty((n, 3))
    heights = np.empty(n)
    k = 0
    for f in range(nf):
        for p in range(npt):
            if sel[f, p]:
                bodies[k] = feet[f]
                points[k] = pts[f, p]
                heights[k] = max(pts[f, p, 2], 0.0)
                k += 1
    return bodies, points, heights, undecided


@njit(cache=True, error_model="numpy")
def floor_contacts_kernel(geom, floor, geom_body):
    """(n,) the bodies touching the floor, one entry per contact: ``geom`` (contacts, 2) the geom pairs of
    the simulator's contacts, ``floor`` (ngeom,) which geoms are the floor's, ``geom_body`` (ngeom,)
    each geom's body; a contact between two floor geoms is not one."""
    out = np.empty(geom.shape[0], np.int64)
    n = 0
    for i in range(geom.shape[0]):
        g1, g2 = geom[i, 0], geom[i, 1]
        if floor[g1]:
            out[n] = geom_body[g2]
            n += 1
        elif floor[g2]:
            out[n] = geom_body[g1]
            n += 1
    return out[:n]


@njit(cache=True, error_model="numpy")
def _up_z(quat):
    """The z axis of the (w, x, y, z) quaternion's rotation, in the world frame."""
    n = np.sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3])
    w, x, y, z = quat[0] / n, quat[1] / n, quat[2] / n, quat[3] / n
    return 2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def frame_check_kernel(qpos, qvel, xpos, body_ids, ref_pos, ref_quat):
    """The per-frame failure measures of a simulated state; see
    :meth:`~physmodpo_plugins.trackers.mujoco_wbc._Episode.check`.

    Returns ``(state, error, tilt)``: ``state`` 0 for a sound state, 1 for NaN or inf anywhere
    in ``qpos``/``qvel``, 2 for divergence (a speed or a root coordinate beyond the
    :class:`~physmodpo_core.tracking.FailureMonitor`'s limits, ``DIVERGENCE_SPEED`` and ``DIVERGENCE_ROOT``);
    ``error`` the mean distance of the bodies ``body_ids`` from ``ref_pos`` (J, 3), m; ``tilt``
    the angle between the root's up axis and the reference root's (quaternion ``ref_quat``), rad.
    """
    vmax = 0.0
    for i in range(len(qvel)):
        a = abs(qvel[i])
        if not np.isfinite(a):
            return 1, np.nan, np.nan
        vmax = max(vmax, a)
    for i in range(len(qpos)):
        if not np.isfinite(qpos[i]):
            return 1, np.nan, np.nan
    if vmax > DIVERGENCE_SPEED or max(abs(qpos[0]), abs(qpos[1]), abs(qpos[2])) > DIVERGENCE_ROOT:
        return 2, np.nan, np.nan
    total = 0.0
    for j in range(len(body_ids)):
        b = body_ids[j]
        d0, d1, d2 = xpos[b, 0] - ref_pos[j, 0], xpos[b, 1] - ref_pos[j, 1], xpos[b, 2] - ref_pos[j, 2]
        total += np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    u0, u1, u2 = _up_z(qpos[3:7])
    r0, r1, r2 = _up_z(ref_quat)
    c = min(max(u0 * r0 + u1 * r1 + u2 * r2, -1.0), 1.0)
    return 0, total / len(body_ids), np.arccos(c)


@njit(cache=True, error_model="numpy")
def central_velocities_mj(fn, m, q, dt, nv):
    """(T, nv) velocities of the positions ``q`` (T, nq) frames ``dt`` apart: ``mj_differentiatePos``
    between frames ``t - 1`` and ``t + 1`` (one-sided at the ends), as
    :meth:`~physmodpo_core.tracking.Reference._velocities` takes them."""
    n = q.shape[0]
    v = np.zeros((n, nv))
    for t in range(n):
        a, b = max(t - 1, 0), min(t + 1, n - 1)
        if a == b:
            continue
        _call_ppdpp(fn[_DIFFERENTIATEPOS], (m, v[t].ctypes.data, (b - a) * dt, q[a].ctypes.data, q[b].ctypes.data))
    return v


@njit(cache=True, error_model="numpy")
def interpolation_kernel(t, fps, n):
    """:func:`~physmodpo_core.tracking.interpolation_point`, compiled: ``(i0, w)``."""
    u = min(max(t * fps, 0.0), n - 1.0)
    i0 = int(u)
    w = u - i0
    if w < 1e-12 or i0 + 1 >= n:
        return i0, 0.0
    return i0, w


@njit(cache=True, error_model="numpy")
def _slerp_kernel(q0, q1, w):
    """``physmodpo_core.tracking._slerp``, compiled (the same operations in the same order)."""
    dot = np.dot(q0, q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = (1.0 - w) * q0 + w * q1
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        q = (math.sin((1.0 - w) * theta) / s) * q0 + (math.sin(w * theta) / s) * q1
    return q / math.sqrt(np.dot(q, q))


@njit(cache=True, error_model="numpy")
def reference_at_kernel(qpos, qvel, qacc, t, fps):
    """(qpos, qvel, qacc) of a reference at time ``t``, as
    :meth:`~physmodpo_core.tracking.Reference.at` interpolates them (linearly, the root quaternion by
    slerp), in new arrays."""
    i0, w = interpolation_kernel(t, fps, qpos.shape[0])
    if not w:
        return qpos[i0].copy(), qvel[i0].copy(), qacc[i0].copy()
    i1 = i0 + 1
    q = (1 - w) * qpos[i0] + w * qpos[i1]
    q[3:7] = _slerp_kernel(qpos[i0, 3:7], qpos[i1, 3:7], w)
    return q, (1 - w) * qvel[i0] + w * qvel[i1], (1 - w) * qacc[i0] + w * qacc[i1]


@njit(cache=True, error_model="numpy")
def bodies_at_kernel(stack, t, fps):
    """(3, ...) pos, vel and acc rows of a :class:`~physmodpo_plugins.trackers._wbc.ReferenceBodies` stack
    (T, 3, k) at time ``t``, linearly interpolated, in a new array."""
    i0, w = interpolation_kernel(t, fps, stack.shape[0])
    if not w:
        return stack[i0].copy()
    return (1 - w) * stack[i0] + w * stack[i0 + 1]


@njit(cache=True, error_model="numpy")
def _cross2(o0, o1, a0, a1, b0, b1):
    return (a0 - o0) * (b1 - o1) - (a1 - o1) * (b0 - o0)


@njit(cache=True, error_model="numpy")
def _nearest_on_segment(p, a0, a1, b0, b1):
    """The point of segment a-b nearest ``p``, as ``clamp_to_polygon`` computes it."""
    ab0, ab1 = b0 - a0, b1 - a1
    t = ((p[0] - a0) * ab0 + (p[1] - a1) * ab1) / max(ab0 * ab0 + ab1 * ab1, 1e-12)
    t = min(max(t, 0.0), 1.0)
    return a0 + t * ab0, a1 + t * ab1


@njit(cache=True, error_model="numpy")
def clamp_to_polygon_kernel(p, pts, margin):
    """:func:`physmodpo_core.feet.clamp_to_polygon`, compiled (the same operations in the same order,
    the hull by the same monotone chain): the point of the hull of ``pts`` (N, 2), shrunk by
    ``margin``, nearest ``p`` (2,), in a new array. ``supported_shift`` calls it once per frame."""
    n = pts.shape[0]
    out = np.empty(2)
    if n == 1:
        out[0], out[1] = pts[0, 0], pts[0, 1]
        return out
    c0, c1 = 0.0, 0.0
    for i in range(n):
        c0 += pts[i, 0]
        c1 += pts[i, 1]
    c0, c1 = c0 / n, c1 / n
    hull = np.empty((2 * n, 2))
    h = 0
    if n < 3:
        for i in range(n):
            hull[i, 0], hull[i, 1] = pts[i, 0], pts[i, 1]
        h = n
    else:
        order = np.empty(n, np.int64)  # by x, then y (insertion sort: stable, as Python's sort)
        for i in range(n):
            j = i
            while j > 0 and (pts[order[j - 1], 0] > pts[i, 0] or
                             (pts[order[j - 1], 0] == pts[i, 0] and pts[order[j - 1], 1] > pts[i, 1])):
                order[j] = order[j - 1]
                j -= 1
            order[j] = i
        chain = np.empty((n + 1, 2))
        for direction in range(2):  # the lower chain, then the upper one
            m = 0
            for k in range(n):
                i = order[k] if direction == 0 else order[n - 1 - k]
                q0, q1 = pts[i, 0], pts[i, 1]
                while m >= 2 and _cross2(chain[m - 2, 0], chain[m - 2, 1], chain[m - 1, 0], chain[m - 1, 1],
                                         q0, q1) <= 0:
                    m -= 1
                chain[m, 0], chain[m, 1] = q0, q1
                m += 1
            for k in range(m - 1):
                hull[h, 0], hull[h, 1] = chain[k, 0], chain[k, 1]
                h += 1
    for i in range(h):
        d0, d1 = hull[i, 0] - c0, hull[i, 1] - c1
        span = np.sqrt(d0 * d0 + d1 * d1)
        num, den = max(span - margin, 0.25 * span), max(span, 1e-9)
        hull[i, 0], hull[i, 1] = c0 + d0 * num / den, c1 + d1 * num / den
    if h < 3:
        out[0], out[1] = _nearest_on_segment(p, hull[0, 0], hull[0, 1], hull[h - 1, 0], hull[h - 1, 1])
        return out
    inside = True
    for i in range(h):
        k = i - 1 if i else h - 1
        if not _cross2(hull[k, 0], hull[k, 1], hull[i, 0], hull[i, 1], p[0], p[1]) >= 0:
            inside = False
            break
    out[0], out[1] = p[0], p[1]
    if inside:
        return out
    best = np.inf
    for i in range(h):
        j = (i + 1) % h
        q0, q1 = _nearest_on_segment(p, hull[i, 0], hull[i, 1], hull[j, 0], hull[j, 1])
        e0, e1 = p[0] - q0, p[1] - q1
        d = np.sqrt(e0 * e0 + e1 * e1)
        if d < best:
            out[0], out[1], best = q0, q1, d
    return out


def warm_up() -> None:
    """Compiles every kernel (into numba's cache) on a small problem with the controller's argument
    types, so that the first tracked motion does not wait for the compiler (``scripts/setup.sh``)."""
    nv, nc = 8, 2
    rng = np.random.default_rng(0)
    A = rng.normal(size=(nv, nv))
    M = A @ A.T + nv * np.eye(nv)
    pyramid = np.abs(rng.normal(size=(3, 4)))
    Jc = rng.normal(size=(3 * nc, nv))
    J3 = np.ascontiguousarray(rng.normal(size=(1, 3, nv)))
    Jc2, bc = contact_rows_kernel(J3, J3.copy(), J3.copy(), J3.copy(), np.zeros((1, 3)), np.zeros(nc, np.int64),
                                  rng.normal(size=(nc, 3)), rng.normal(size=nv), np.array([0.0, 0.01]), 20.0, 100.0)
    for U in (np.zeros((0, nv)), rng.normal(size=(3, nv))):
        ok, q0, Q, Hb, gb = schur_stage(M, rng.normal(size=nv), rng.normal(size=nv), np.ones(nv), U,
                                        np.zeros(nv), Jc, bc, pyramid, 1e-3)
        force_stage(M, rng.normal(size=nv), Hb, gb, q0, Q, Jc, pyramid, 10.0, np.array([0.0, 0.0, 9.81]), 100.0,
                    np.zeros((3, 0)), np.zeros(3), 0.0, 1e-4, np.zeros(0, np.bool_), np.arange(6, nv),
                    np.ones(nv - 6), 3, 1e5)
    bounded_qp_kernel(M, rng.normal(size=nv), np.ones(nv, np.bool_), 3 * nv + 10)
    edge_columns(Jc, pyramid, nv)
    sole_contacts_kernel(rng.normal(size=(3, 3)), rng.normal(size=(3, 9)), np.arange(1, 3), rng.normal(size=(2, 4, 3)),
                         np.ones(2, np.bool_), np.ones((2, 4), np.bool_), 0.01, np.zeros(2, np.bool_))
    qpos = np.r_[np.zeros(3), 1.0, np.zeros(nv - 3)]
    desired_qacc_kernel(qpos, np.zeros(nv), qpos.copy(), np.zeros(nv), np.zeros(nv), np.eye(3), np.zeros(3),
                        64.0, 16.0, 144.0, 24.0)
    predicted_ctrl_kernel(np.zeros(nv - 6), np.zeros(nv - 6), np.zeros(nv - 6), np.zeros(nv - 6), np.ones(nv - 6),
                          np.ones(nv - 6), 0.002, 8)
    ref_pos = rng.normal(size=(3, 3))
    ref_pos.setflags(write=False)  # as the tracker passes it: a frame of a motion's read-only positions
    frame_check_kernel(qpos, np.zeros(nv), rng.normal(size=(3, 3)), np.arange(3, dtype=np.int64), ref_pos,
                       qpos[3:7].copy())
    state_ctrl_kernel(qpos, np.zeros(nv), np.arange(7, nv + 1), np.arange(6, nv), np.zeros(nv - 6),
                                       np.zeros(nv), np.ones(nv - 6), np.ones(nv - 6), 0.002, 8)
    torques_kernel(M, np.zeros(nv), np.zeros(nv), np.zeros(nv), np.arange(6, nv), np.ones(nv - 6))
    floor_contacts_kernel(np.zeros((2, 2), np.int32), np.array([True, False]), np.zeros(2, np.int32))
    for k in (1, 2, 5):
        clamp_to_polygon_kernel(np.zeros(2), rng.normal(size=(k, 2)), 0.01)
    for t in (0.0, 0.05):
        reference_at_kernel(np.tile(qpos, (3, 1)), np.zeros((3, nv)), np.zeros((3, nv)), t, 30.0)
        bodies_at_kernel(np.zeros((3, 3, 3)), t, 30.0)
    fn = mujoco_functions()
    if fn is None:
        return
    # the kernels that call MuJoCo need a real model and data: a free body with a hinged arm
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body pos="0 0 1"><freejoint/><geom size="0.1" mass="1"/>'
        '<body pos="0.2 0 0"><joint type="hinge" axis="0 1 0"/><geom size="0.05" mass="0.5"/></body>'
        '</body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = model.nv
    q_ref = data.qpos.copy()
    desired_qacc_mj(fn, data.qpos, data.qvel, q_ref, np.zeros(n), np.zeros(n), 64.0, 16.0, 144.0, 24.0)
    contact_rows_mj(fn, model._address, data._address, np.array([1, 2], np.int64), data.xpos, np.zeros(nc, np.int64),
                    rng.normal(size=(nc, 3)), data.qvel, np.array([0.0, 0.01]), 20.0, 100.0)
    pos = data.subtree_com[1].copy()
    com_feedback_mj(fn, model._address, data._address, data.subtree_com, data.qvel, pos, np.zeros(3), np.zeros(3),
                    36.0, 12.0)
    centroidal_mj(fn, model._address, data._address, data.qpos, data.qvel, data.subtree_com, data.subtree_angmom,
                  np.tile(data.qpos, (2, 1)), np.zeros((2, n)))
    central_velocities_mj(fn, model._address, np.tile(data.qpos, (3, 1)), 1 / 30, n)
    bodies = np.array([1, 2], np.int64)
    for U in (np.zeros((0, n)), rng.normal(size=(3, n))):
        joint_qp_mj(fn, model._address, data._address, data.qpos, data.qvel, data.xpos, data.subtree_com,
                    data.subtree_angmom, np.ascontiguousarray(M[:n, :n]),
                    np.zeros(n), q_ref, np.zeros(n), np.zeros(n), np.ones(n), U, np.zeros(n), bodies,
                    np.zeros(nc, np.int64), rng.normal(size=(nc, 3)), np.array([0.0, 0.01]), pos, np.zeros(3),
                    np.zeros(3), np.zeros(3), np.zeros(3), pyramid, np.zeros(0, np.bool_), np.arange(6, n),
                    np.ones(n - 6), np.ones(len(JOINT_QP_GAINS)))
    for nt in (0, 1):
        joint_qp_tasks_mj(fn, model._address, data._address, data.qpos, data.qvel, data.xpos, data.subtree_com,
                          data.subtree_angmom, np.ascontiguousarray(M[:n, :n]), np.zeros(n), q_ref, np.zeros(n),
                          np.zeros(n), np.ones(n), np.full(nt, 2, np.int64), np.zeros((nt, 3)), np.zeros((nt, 3)),
                          np.zeros((nt, 3)), np.ones(nt), bodies, np.zeros(nc, np.int64), rng.normal(size=(nc, 3)),
                          np.array([0.0, 0.01]), pos, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), pyramid,
                          np.zeros(0, np.bool_), np.arange(6, n), np.ones(n - 6), np.ones(len(JOINT_QP_GAINS)))
