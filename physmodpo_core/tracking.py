"""Shared machinery of the physics trackers: reference preparation, contact schedules,
failure detection and result assembly. Simulator-neutral where it can be; the MuJoCo
model of the embodiment is the common description of the body.

A tracker episode:

1. :class:`Reference` turns the kinematic motion into generalised positions, cleaned
   (hinge angles unwrapped and kept inside the joint ranges, lightly smoothed) and
   differentiated to velocities and accelerations, interpolated at any time;
2. :func:`foot_contacts_from_reference` gives, per foot body and frame, whether the
   reference has that foot planted;
3. the controller runs; :class:`FailureMonitor` ends the episode early on a fall, a
   NaN, divergence or a tracking error beyond the bound, with a reason;
4. :func:`assemble_result` samples the realised state at the reference's frame times
   into a :class:`~physmodpo_core.types.TrackResult` with per-frame diagnostics.
"""

from __future__ import annotations

import math

from dataclasses import dataclass, field

import numpy as np

from .rotations import quat_normalize
from .types import Condition, Motion, TrackResult

__all__ = ["Reference", "foot_contacts_from_reference", "FailureMonitor", "assemble_result",
           "body_position_error", "local_body_error", "gaussian_smooth", "SMOOTH_EDGES", "TimeCache",
           "interpolation_point"]


#: the ways :func:`gaussian_smooth` pads the ends of a signal
SMOOTH_EDGES = ("replicate", "linear")


def gaussian_smooth(x: np.ndarray, sigma_frames: float, edge: str = "replicate") -> np.ndarray:
    """Gaussian smoothing along axis 0 (no-op for sigma <= 0).

    ``edge`` says how the ends are padded: ``"replicate"`` repeats the end frames, which pulls a
    moving signal's ends towards its interior (a body running at 3 m/s starts about 5 cm ahead of
    where it is with 2 frames of smoothing); ``"linear"`` reflects the signal through its end
    values (``2 x[0] - x[k]``), which keeps a steady motion's ends and velocities unbiased.
    """
    if edge not in SMOOTH_EDGES:
        raise ValueError(f"edge must be one of {SMOOTH_EDGES}, got {edge!r}")
    if sigma_frames <= 0 or x.shape[0] < 3:
        return np.array(x, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    r = int(np.ceil(3 * sigma_frames))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    if edge == "linear":
        m = min(r, x.shape[0] - 1)
        head = 2 * x[:1] - x[m:0:-1]
        tail = 2 * x[-1:] - x[-2:-m - 2:-1]
        head = np.concatenate([np.repeat(head[:1], r - m, 0), head])
        tail = np.concatenate([tail, np.repeat(tail[-1:], r - m, 0)])
    else:
        head, tail = np.repeat(x[:1], r, 0), np.repeat(x[-1:], r, 0)
    pad = np.concatenate([head, x, tail])
    out = np.zeros_like(x)
    for i, w in enumerate(k):
        out += w * pad[i:i + x.shape[0]]
    return out


class Reference:
    """A kinematic reference as MuJoCo generalised coordinates, interpolated in time.

    Args:
        embodiment: provides ``motion_to_qpos`` and ``joint_limits``.
        model: the embodiment's compiled ``mujoco.MjModel`` (for ``mj_differentiatePos``).
        motion: the reference on ``embodiment.skeleton`` (any frame rate).
        smooth_s: standard deviation (s) of the Gaussian smoothing before differentiation.
        limit_margin: radians kept inside each joint range.
    """

    def __init__(self, embodiment, model, motion: Motion, smooth_s: float = 0.04, limit_margin: float = 0.02,
                 edge: str = "replicate"):
        import mujoco

        self.motion = motion
        self.fps = float(motion.fps)
        q = np.array(embodiment.motion_to_qpos(motion), dtype=np.float64)
        raw_q = q.copy()
        q[:, 7:] = np.unwrap(q[:, 7:], axis=0)
        lim = np.asarray(embodiment.joint_limits, dtype=np.float64)
        lo, hi = lim[:, 0] + limit_margin, lim[:, 1] - limit_margin
        # an unwrapped angle that left (-pi, pi] may still be inside the range modulo 2 pi
        q[:, 7:] = np.clip(q[:, 7:], lo, hi)
        self.limit_clipped = float(np.mean(np.abs(q[:, 7:] - np.unwrap(raw_q[:, 7:], axis=0)) > 1e-9))
        sig = smooth_s * self.fps
        quat = _sign_continuous(q[:, 3:7])  # before averaging
        q[:, :3] = gaussian_smooth(q[:, :3], sig, edge)
        q[:, 3:7] = quat_normalize(gaussian_smooth(quat, sig, edge))
        q[:, 7:] = gaussian_smooth(q[:, 7:], sig, edge)
        n, nv = q.shape[0], model.nv
        dt = 1.0 / self.fps
        v = self._velocities(model, q, dt)
        acc = np.zeros((n, nv))
        if n > 2:
            acc[1:-1] = (v[2:] - v[:-2]) / (2 * dt)
            acc[0], acc[-1] = acc[1], acc[-2]
        self.qpos, self.qvel, self.qacc = q, v, acc
        self.duration = (n - 1) / self.fps
        self._at = TimeCache()  # t -> (qpos, qvel, qacc)

    @staticmethod
    def _velocities(model, q: np.ndarray, dt: float) -> np.ndarray:
        """(T, nv) velocities of the positions ``q`` (T, nq) frames ``dt`` apart: ``mj_differentiatePos``
        between frames ``t - 1`` and ``t + 1`` (one-sided at the ends)."""
        import mujoco

        n, nv = q.shape[0], model.nv
        v = np.zeros((n, nv))
        tmp = np.zeros(nv)
        for t in range(n):
            a, b = max(t - 1, 0), min(t + 1, n - 1)
            if a == b:
                continue
            mujoco.mj_differentiatePos(model, tmp, (b - a) * dt, q[a], q[b])
            v[t] = tmp
        return v

    @property
    def n_frames(self) -> int:
        return self.qpos.shape[0]

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qpos, qvel, qacc) at time ``t`` seconds (clamped to the clip); the root quaternion by slerp.

        Fresh arrays on every call (the interpolation of each time is computed once and kept)."""
        hit = self._at.get(t)
        if hit is None:
            i0, w = interpolation_point(t, self.fps, self.qpos.shape[0])
            if not w:
                hit = self.qpos[i0], self.qvel[i0], self.qacc[i0]
            else:
                i1 = i0 + 1
                q = (1 - w) * self.qpos[i0] + w * self.qpos[i1]
                q[3:7] = _slerp(self.qpos[i0, 3:7], self.qpos[i1, 3:7], w)
                hit = q, (1 - w) * self.qvel[i0] + w * self.qvel[i1], (1 - w) * self.qacc[i0] + w * self.qacc[i1]
            self._at.put(t, hit)
        return hit[0].copy(), hit[1].copy(), hit[2].copy()


def _sign_continuous(quat: np.ndarray) -> np.ndarray:
    """The quaternions ``quat`` (T, 4), each negated where needed so that consecutive ones have a
    non-negative dot product (the same rotations, without the jumps averaging would smear).

    Frame ``t`` is negated when the negations before it and the sign of its dot product with the
    original frame ``t - 1`` disagree: the frame-by-frame rule, without a Python loop over frames.
    """
    quat = np.array(quat, dtype=np.float64)
    if len(quat) > 1:
        turn = np.einsum("ij,ij->i", quat[1:], quat[:-1]) < 0
        flipped = np.r_[False, np.logical_xor.accumulate(turn)]
        quat[flipped] = -quat[flipped]
    return quat


def interpolation_point(t: float, fps: float, n: int) -> tuple[int, float]:
    """``(i0, w)``: time ``t`` (clamped to the clip of ``n`` frames) lies ``w`` of the way from frame
    ``i0`` to the next; ``w`` is exactly 0 on a frame (and at the clip's end).

    The whole-body trackers carry a compiled copy of this and of :func:`_slerp`
    (``physmodpo_plugins.trackers._wbc_kernels``; numba cannot call these, and a jitted wrapper's
    cache would not notice a change here); a test holds the two to the same values bitwise."""
    u = min(max(t * fps, 0.0), n - 1.0)
    i0 = int(u)
    w = u - i0
    if w < 1e-12 or i0 + 1 >= n:
        return i0, 0.0
    return i0, w


class TimeCache(dict):
    """Values kept per time (seconds): a tracker asks for the same times again (the checks, the
    lookahead's rollouts). Cleared when it holds :attr:`LIMIT` entries, so it stays small."""

    LIMIT = 8192

    def put(self, t: float, value):
        if len(self) >= self.LIMIT:
            self.clear()
        self[t] = value
        return value


def _slerp(q0: np.ndarray, q1: np.ndarray, w: float) -> np.ndarray:
    """Slerp between two unit quaternions (one pair; :func:`quat_slerp` without its broadcasting)."""
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = (1.0 - w) * q0 + w * q1
    else:
        theta = math.acos(min(dot, 1.0))
        s = math.sin(theta)
        q = (math.sin((1.0 - w) * theta) / s) * q0 + (math.sin(w * theta) / s) * q1
    return q / math.sqrt(float(q @ q))


def foot_contacts_from_reference(sole_heights: np.ndarray, sole_speeds: np.ndarray, height: float = 0.035,
                                 speed: float = 0.6) -> np.ndarray:
    """(T, F) planted flags: the foot body's lowest sole point is low and the body slow.

    ``sole_heights`` (T, F) lowest sole-point height per foot body; ``sole_speeds`` (T, F)
    horizontal speed of the body. Isolated one-frame flickers are removed.
    """
    c = (sole_heights < height) & (sole_speeds < speed)
    if c.shape[0] >= 3:
        c[1:-1] |= c[:-2] & c[2:]
        c[1:-1] &= c[:-2] | c[2:]
    return c


def body_position_error(sim_positions: np.ndarray, ref_positions: np.ndarray) -> np.ndarray:
    """Per-frame mean over bodies of the global position error (PHC style), metres."""
    d = np.asarray(sim_positions) - np.asarray(ref_positions)
    return np.sqrt(np.add.reduce(d * d, axis=-1)).mean(-1)  # np.linalg.norm(d, axis=-1), without its overhead


def local_body_error(sim_positions: np.ndarray, ref_positions: np.ndarray, root: int = 0) -> np.ndarray:
    """Per-frame mean over bodies of the position error relative to the root body (``root``), metres:
    the pose's error without the body's global placement (PHC's MPJPE beside the global error of
    :func:`body_position_error`). A body that follows the pose but drifts has a small local error."""
    sim = np.asarray(sim_positions, dtype=np.float64)
    ref = np.asarray(ref_positions, dtype=np.float64)
    return body_position_error(sim - sim[..., root:root + 1, :], ref - ref[..., root:root + 1, :])


#: a state diverged when a generalised speed exceeds this (m/s or rad/s) ...
DIVERGENCE_SPEED = 1e3
#: ... or a root coordinate this (m)
DIVERGENCE_ROOT = 1e3


@dataclass
class FailureMonitor:
    """Ends an episode early, with a reason.

    Attributes:
        max_error: bound (m) on the per-frame mean body position error.
        min_root_height: the root may sink at most this far below the reference's root height (m).
        max_tilt: radians between the root's up axis and the reference root's up axis.
        ground_clearance: a non-foot body touching the floor counts as a fall unless the
            reference has that body within this height of the floor (rolls, crawls, get-ups).
    """

    max_error: float = 0.5
    min_root_height: float = 0.35
    max_tilt: float = 1.2
    ground_clearance: float = 0.15
    reason: str = ""
    frame: int = -1
    history: list = field(default_factory=list)

    def check_state(self, qpos: np.ndarray, qvel: np.ndarray, frame: int) -> bool:
        """False (with ``reason``) on NaN or divergence."""
        vmax, pmax = np.abs(qvel).max(), np.abs(qpos).max()  # NaN or inf anywhere makes its maximum so
        if not (np.isfinite(vmax) and np.isfinite(pmax)):
            return self._fail("nan", frame)
        if vmax > DIVERGENCE_SPEED or np.abs(qpos[:3]).max() > DIVERGENCE_ROOT:
            return self._fail("divergence", frame)
        return True

    def check_pose(self, root_z: float, ref_root_z: float, up: np.ndarray, ref_up: np.ndarray, error: float,
                   bad_contact: str, frame: int) -> bool:
        """False (with ``reason``) on a fall or a tracking error beyond :attr:`max_error`."""
        return self.check_pose_tilt(root_z, ref_root_z, float(np.arccos(np.clip(np.dot(up, ref_up), -1.0, 1.0))),
                                    error, bad_contact, frame)

    def check_pose_tilt(self, root_z: float, ref_root_z: float, tilt: float, error: float, bad_contact: str,
                        frame: int) -> bool:
        """:meth:`check_pose` given the angle (rad) between the root's up axis and the reference root's."""
        if bad_contact:
            return self._fail(f"fall: {bad_contact} touched the floor", frame)
        if root_z < ref_root_z - self.min_root_height:
            return self._fail("fall: root height", frame)
        if tilt > self.max_tilt:
            return self._fail("fall: orientation", frame)
        if error > self.max_error:
            return self._fail("tracking_error", frame)
        return True

    def _fail(self, reason: str, frame: int) -> bool:
        self.reason, self.frame = reason, frame
        return False


def assemble_result(embodiment, reference: Motion, qpos_frames: list[np.ndarray], diagnostics: dict,
                    monitor: FailureMonitor, info: dict, assist_impulse: float = 0.0,
                    condition: Condition | None = None) -> TrackResult:
    """Build the TrackResult from the realised generalised positions sampled at frame times.

    ``diagnostics`` holds per-frame lists (as long as ``qpos_frames``). ``body_pos_error``
    is added here against the raw reference positions.
    """
    success = not monitor.reason
    if not qpos_frames:
        qpos_frames = [embodiment.motion_to_qpos(reference.slice(0, 1))[0]]
    q = np.array(qpos_frames)
    realised = embodiment.qpos_to_motion(q, reference.fps)
    realised = realised.replace(name=reference.name, meta={**reference.meta, "tracked": True},
                                extras={"qpos": q})
    n = realised.n_frames
    diag = {k: np.asarray(v)[:n] for k, v in diagnostics.items()}
    diag["body_pos_error"] = body_position_error(realised.positions, reference.positions[:n])
    return TrackResult(reference=reference, motion=realised, success=success, failure_reason=monitor.reason,
                       failure_frame=monitor.frame if not success else -1, diagnostics=diag,
                       assist_impulse=float(assist_impulse), info=info)
