"""Retarget global joint positions to the SMPL skeleton.

Pipeline (:func:`retarget_positions` for one clip, :func:`retarget_many` for a
batch fitted together):

1. resample the targets to :data:`~physmodpo_core.types.CANONICAL_FPS` (linear);
2. scale them to SMPL's size by the ratio of SMPL's leg length (hip-knee-ankle)
   to the source's (median over frames);
3. centre the first frame's root horizontally at the origin (optional);
4. initialise SMPL local rotations analytically (pelvis frame from hips and
   spine, then each bone swung onto its target direction, no twist);
5. refine root translation + local axis-angle rotations by L-BFGS in torch,
   batched over all frames: weighted squared position error, plus a small
   rotation-magnitude regulariser (defines the twist the positions leave
   free) and a temporal smoothness term on the local rotation matrices;
6. put the feet on the ground: shift vertically so the lowest sole over the
   clip touches z = 0 (the soles are the foot boxes of :mod:`physmodpo_core.feet`;
   other joints count with :data:`BODY_CLEARANCE` so a lying or crawling body
   does not sink).

The fit error is returned with each clip: mean and max position error (metres, after
scaling) over the position-matched joints (pelvis and legs), and the mean angle (degrees)
between fitted and source upper-body bone directions (matched by direction, since torso
proportions vary too much between skeletons to be matched by position).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..rotations import matrix_to_quat, quat_to_axis_angle
from ..skeleton import SMPL_JOINTS, fk, fk_torch, smpl_skeleton
from ..feet import ANKLE_SOLE_HEIGHT, lowest_sole
from ..types import CANONICAL_FPS, Motion, MotionError

__all__ = [
    "ANKLE_SOLE_HEIGHT",
    "BODY_CLEARANCE",
    "FitReport",
    "retarget_positions",
    "retarget_many",
    "resample_positions",
    "ground_offset",
]

#: Clearance kept between the floor and any other joint (hands, knees, head...) (metres).
BODY_CLEARANCE = 0.05

_J = {n: i for i, n in enumerate(SMPL_JOINTS)}
#: The child whose direction each limb joint's swing is initialised from. The spine, neck and
#: collars start at identity: their targets are sparse or interpolated (a source chest can sit
#: below SMPL's spine2), and swinging them onto such targets folds the spine by up to pi.
_PRIMARY_CHILD = {
    "left_hip": "left_knee", "left_knee": "left_ankle", "left_ankle": "left_foot",
    "right_hip": "right_knee", "right_knee": "right_ankle", "right_ankle": "right_foot",
    "left_shoulder": "left_elbow", "left_elbow": "left_wrist",
    "left_wrist": "left_hand",
    "right_shoulder": "right_elbow", "right_elbow": "right_wrist",
    "right_wrist": "right_hand",
}


def _reg_scale() -> np.ndarray:
    """Multiplier (24, 3) of the rotation regulariser per joint and axis-angle component.

    The torso and collars bend little in people, so the fit spreads a pose over the limbs rather
    than folding the spine or flipping a collar; knees and elbows are hinges in all but name, so
    rotation off their flexion axis (y for knees, z for elbows) is expensive and the hip or
    shoulder twists instead.
    """
    out = np.ones((len(SMPL_JOINTS), 3))
    out[0] = 0.0
    for n in ("spine1", "spine2", "spine3", "neck", "left_collar", "right_collar"):
        out[_J[n]] = 30.0
    for side in ("left", "right"):
        out[_J[f"{side}_knee"]] = (30.0, 1.0, 30.0)
        out[_J[f"{side}_elbow"]] = (30.0, 30.0, 1.0)
    return out


_REG_SCALE = _reg_scale()


@dataclass(frozen=True)
class FitReport:
    name: str
    frames: int
    seconds: float
    mean_error: float
    max_error: float
    scale: float
    ground_shift: float
    direction_error_deg: float = 0.0

    def as_dict(self) -> dict:
        return {"name": self.name, "frames": self.frames, "seconds": round(self.seconds, 4),
                "mean_error_m": float(self.mean_error), "max_error_m": float(self.max_error),
                "direction_error_deg": float(self.direction_error_deg),
                "scale": float(self.scale), "ground_shift_m": float(self.ground_shift)}


def resample_positions(x: np.ndarray, fps: float, target_fps: float = CANONICAL_FPS) -> np.ndarray:
    """Linear resampling of (T, ...) arrays on the same time grid as :meth:`Motion.resample`."""
    x = np.asarray(x, dtype=np.float64)
    if abs(fps - target_fps) < 1e-6:
        return x
    n = x.shape[0]
    t_last = (n - 1) / fps
    n_out = int(np.floor(t_last * target_fps + 1e-6)) + 1
    u = np.clip(np.arange(n_out) / target_fps * fps, 0.0, n - 1)
    i0 = np.floor(u).astype(int)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (u - i0).reshape((-1,) + (1,) * (x.ndim - 1))
    return x[i0] * (1 - w) + x[i1] * w


def _leg_length(p: np.ndarray, weights: np.ndarray) -> float:
    vals = []
    for side in ("left", "right"):
        h, k, a = _J[f"{side}_hip"], _J[f"{side}_knee"], _J[f"{side}_ankle"]
        if weights[h] > 0 and weights[k] > 0 and weights[a] > 0:
            vals.append(np.linalg.norm(p[:, k] - p[:, h], axis=-1) + np.linalg.norm(p[:, a] - p[:, k], axis=-1))
    if not vals:
        raise MotionError("retargeting needs the hip, knee and ankle of at least one leg")
    return float(np.median(np.concatenate(vals)))


def _smpl_leg_length() -> float:
    off = smpl_skeleton().offsets
    return float(np.mean([np.linalg.norm(off[_J[f"{s}_knee"]]) + np.linalg.norm(off[_J[f"{s}_ankle"]])
                          for s in ("left", "right")]))


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimal rotations (N, 3, 3) taking directions a (N, 3) onto b (N, 3)."""
    a, b = _normalize(a), _normalize(b)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    # antiparallel: rotate by pi about any axis perpendicular to a
    anti = c < -0.999999
    if np.any(anti):
        perp = np.cross(a[anti], np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[bad] = np.cross(a[anti][bad], np.array([0.0, 1.0, 0.0]))
        v[anti] = _normalize(perp) * 1e-6
        c = c.copy()
    k = np.zeros(a.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    f = 1.0 / np.maximum(1.0 + c, 1e-9)
    r = np.eye(3) + k + (k @ k) * f[..., None, None]
    if np.any(anti):
        ax = _normalize(v[anti])
        r[anti] = 2.0 * ax[:, :, None] * ax[:, None, :] - np.eye(3)
    return r


def _init_pose(targets: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Analytic initial root position (N, 3) and local rotations (N, 24, 3, 3)."""
    sk = smpl_skeleton()
    n = targets.shape[0]
    has = weights > 0
    # pelvis frame: left from hips (or shoulders), up towards the spine/neck
    left = np.zeros((n, 3))
    for a, b in (("left_hip", "right_hip"), ("left_shoulder", "right_shoulder")):
        if has[_J[a]] and has[_J[b]]:
            left = targets[:, _J[a]] - targets[:, _J[b]]
            break
    rest_hips = 0.5 * (sk.offsets[_J["left_hip"]] + sk.offsets[_J["right_hip"]])
    centre = None
    if has[_J["left_hip"]] and has[_J["right_hip"]]:
        centre = 0.5 * (targets[:, _J["left_hip"]] + targets[:, _J["right_hip"]])
    elif has[_J["pelvis"]]:
        centre = targets[:, _J["pelvis"]] + rest_hips
    top = None
    for name in ("spine3", "neck", "spine2", "head"):
        if has[_J[name]]:
            top = targets[:, _J[name]]
            break
    if centre is None:
        raise MotionError("retargeting needs the hips or the pelvis")
    up = (top - centre) if top is not None else np.tile([0.0, 0.0, 1.0], (n, 1))
    left = _normalize(left if np.any(left) else np.tile([0.0, 1.0, 0.0], (n, 1)))
    up = _normalize(up - np.sum(up * left, -1, keepdims=True) * left)
    fwd = np.cross(left, up)
    root_rot = np.stack([fwd, left, up], axis=-1)
    if has[_J["left_hip"]] and has[_J["right_hip"]]:
        root_pos = centre - np.einsum("nij,j->ni", root_rot, rest_hips)
    else:
        root_pos = targets[:, _J["pelvis"]].copy()

    local = np.broadcast_to(np.eye(3), (n, sk.n_joints, 3, 3)).copy()
    local[:, 0] = root_rot
    glob = np.zeros_like(local)
    pos = np.zeros((n, sk.n_joints, 3))
    glob[:, 0], pos[:, 0] = root_rot, root_pos
    for j in range(1, sk.n_joints):
        p = sk.parents[j]
        pos[:, j] = pos[:, p] + np.einsum("nij,j->ni", glob[:, p], sk.offsets[j])
        child = _PRIMARY_CHILD.get(SMPL_JOINTS[j])
        if child is not None and has[_J[child]]:
            c = _J[child]
            v = np.einsum("nij,j->ni", glob[:, p], sk.offsets[c])
            d = targets[:, c] - pos[:, j]
            r = _swing(v, d)
            local[:, j] = np.swapaxes(glob[:, p], -1, -2) @ r @ glob[:, p]
        glob[:, j] = glob[:, p] @ local[:, j]
    return root_pos, local


def ground_offset(positions: np.ndarray, world_rotations: np.ndarray, stance: np.ndarray | None = None) -> float:
    """Vertical shift (to add) that puts the clip's soles on z = 0.

    ``positions`` (T, 24, 3) and ``world_rotations`` (T, 24, 3, 3) of SMPL joints; the soles
    are the foot boxes of :mod:`physmodpo_core.feet`, which the SMPL embodiment collides with.
    With ``stance`` (T,) flags of frames on which a foot stands flat, the median lowest sole
    over those frames goes to z = 0 (a toe dipping at push-off, which a rigid SMPL toe
    cannot follow, does not lift the whole clip); otherwise the lowest sole of the clip
    does. Other joints keep :data:`BODY_CLEARANCE` from the floor either way, so a lying or
    crawling body does not sink.
    """
    z = positions[..., 2]
    others = [j for j in range(z.shape[1]) if SMPL_JOINTS[j] not in
              ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    soles = lowest_sole(smpl_skeleton(), positions, world_rotations)
    if stance is not None and np.any(stance):
        feet = float(np.median(soles[np.asarray(stance, bool)]))
    else:
        feet = float(soles.min())
    return -min(feet, float((z[:, others] - BODY_CLEARANCE).min()))


#: Joints matched by position (legs and pelvis: the source is scaled by leg length, so their
#: positions are consistent with SMPL's bones and keep the feet where the source put them).
_POSITION_JOINTS = frozenset({"pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
                              "right_ankle", "left_foot", "right_foot"})
#: Weight of the bone-direction term (squared unit-vector error) against squared metres:
#: about the square of a typical upper-body bone length.
DIRECTION_WEIGHT = 0.06
_HIP_CENTRE = -1


def _direction_pairs(weights: np.ndarray) -> list[tuple[int, int, float]]:
    """Upper-body bones to match by direction: (mapped ancestor or hip centre, joint, weight).

    Torso proportions differ between people and capture skeletons far more than leg
    proportions do; matching the upper body by position with SMPL's fixed bone lengths would
    fold the spine to shorten it. Directions are scale-free.
    """
    sk = smpl_skeleton()
    pairs = []
    for j, name in enumerate(SMPL_JOINTS):
        if name in _POSITION_JOINTS or weights[j] <= 0:
            continue
        a = sk.parents[j]
        while a > 0 and weights[a] <= 0:
            a = sk.parents[a]
        if a == 0 and weights[0] <= 0:
            a = _HIP_CENTRE
        pairs.append((a, j, float(weights[j])))
    return pairs


def _point(pos, a: int):
    return 0.5 * (pos[..., _J["left_hip"], :] + pos[..., _J["right_hip"], :]) if a == _HIP_CENTRE else pos[..., a, :]


def direction_errors(positions: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(T, P) angles (radians) between fitted and source upper-body bone directions."""
    out = []
    for a, b, _ in _direction_pairs(weights):
        d1 = _normalize(positions[:, b] - _point(positions, a))
        d2 = _normalize(targets[:, b] - _point(targets, a))
        out.append(np.arccos(np.clip(np.sum(d1 * d2, -1), -1.0, 1.0)))
    return np.stack(out, -1) if out else np.zeros((positions.shape[0], 0))


#: Weight of the flat-sole term (squared metres of sole-corner height spread) on stance frames.
FLAT_FOOT_WEIGHT = 10.0


def stance_frames(targets: np.ndarray, seg_start: np.ndarray, fps: float = CANONICAL_FPS,
                  height: float = 0.04, speed: float = 0.4) -> np.ndarray:
    """(N, 4) flags for left ankle, left toe, right ankle, right toe: that sole should be flat.

    A toe is planted when the source toe joint is near its clip's lowest height and slow; an
    ankle (heel and midfoot) when, in addition, the source ankle is near its lowest height.
    """
    out = np.zeros((targets.shape[0], 4), dtype=bool)
    starts = list(np.nonzero(seg_start)[0]) + [targets.shape[0]]
    for a, b in zip(starts[:-1], starts[1:]):
        seg = targets[a:b]
        for k, side in enumerate(("left", "right")):
            ankle, toe = seg[:, _J[f"{side}_ankle"]], seg[:, _J[f"{side}_foot"]]
            v = np.linalg.norm(np.gradient(toe[:, :2], axis=0), axis=-1) * fps if len(seg) > 1 else np.zeros(len(seg))
            toe_down = (toe[:, 2] - toe[:, 2].min() < height) & (v < speed)
            out[a:b, 2 * k + 1] = toe_down
            out[a:b, 2 * k] = toe_down & (ankle[:, 2] - ankle[:, 2].min() < height)
    return out


def _first(n: int) -> np.ndarray:
    seg = np.zeros(n, dtype=bool)
    seg[0] = True
    return seg


def lower_feet_to_soles(targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Move the source ankle and toe targets to where SMPL's joints sit above a flat sole.

    Capture skeletons place the ankle and toe joints at other heights above the floor than
    SMPL does (Bandai-Namco's ankle is ~11.5 cm up, SMPL's 8 cm). On the clip's stance
    frames the source floor is z = 0 (as every importer leaves it), so the median stance
    heights of the source joints say how far to move them; they move along the foot's own
    down direction, which is -z whenever the foot is flat.
    """
    out = np.array(targets, dtype=np.float64)
    sk = smpl_skeleton()
    rest = sk.rest_positions()
    sole_z = min(rest[_J["left_ankle"], 2], rest[_J["right_ankle"], 2]) - ANKLE_SOLE_HEIGHT
    stance = stance_frames(out, _first(len(out)))
    for k, side in enumerate(("left", "right")):
        a, f = _J[f"{side}_ankle"], _J[f"{side}_foot"]
        if weights[a] <= 0 or weights[f] <= 0 or not stance[:, 2 * k].any():
            continue
        drop_a = float(np.median(out[stance[:, 2 * k], a, 2])) - (rest[a, 2] - sole_z)
        drop_t = float(np.median(out[stance[:, 2 * k + 1], f, 2])) - (rest[f, 2] - sole_z)
        d = out[:, f] - out[:, a]
        horiz = np.linalg.norm(d[:, :2], axis=-1)
        pitch = np.arctan2(-d[:, 2], horiz)
        phi = pitch - float(np.median(pitch[stance[:, 2 * k]]))  # toe-down rotation from flat
        heading = d[:, :2] / np.maximum(horiz[:, None], 1e-9)
        down = np.concatenate([heading * -np.sin(phi)[:, None], -np.cos(phi)[:, None]], axis=-1)
        out[:, a] += drop_a * down
        out[:, f] += drop_t * down
    return out


def calibrate_foot_pitch(targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Rotate each source ankle-to-toe vector so that a flat source foot gives a flat SMPL foot.

    Capture skeletons put the ankle and toe joints at other heights above the sole than SMPL
    does, so the source's ankle-to-toe direction on a flat foot is pitched differently from
    SMPL's rest direction. The offset is measured on the clip's stance frames (median) and
    removed from every frame, about the foot's horizontal lateral axis.
    """
    out = np.array(targets, dtype=np.float64)
    rest = smpl_skeleton().offsets
    stance = stance_frames(out, _first(len(out)))
    for k, side in enumerate(("left", "right")):
        a, f = _J[f"{side}_ankle"], _J[f"{side}_foot"]
        if weights[a] <= 0 or weights[f] <= 0 or not stance[:, 2 * k].any():
            continue
        d = out[:, f] - out[:, a]
        horiz = np.linalg.norm(d[:, :2], axis=-1)
        pitch = np.arctan2(-d[:, 2], horiz)  # positive = toe below ankle
        smpl_pitch = np.arctan2(-rest[f, 2], np.linalg.norm(rest[f, :2]))
        delta = float(np.median(pitch[stance[:, 2 * k]]) - smpl_pitch)
        # rotate each d by -delta about the axis perpendicular to its heading in the horizontal plane
        heading = d[:, :2] / np.maximum(horiz[:, None], 1e-9)
        new_pitch = pitch - delta
        length = np.linalg.norm(d, axis=-1)
        d_new = np.concatenate([heading * (length * np.cos(new_pitch))[:, None],
                                -(length * np.sin(new_pitch))[:, None]], axis=-1)
        out[:, f] = out[:, a] + d_new
    return out


def _fit(targets: np.ndarray, weights: np.ndarray, seg_start: np.ndarray, iters: int,
         reg: float, smooth: float) -> tuple[np.ndarray, np.ndarray]:
    """L-BFGS refinement; returns root_pos (N, 3) and local quaternions (N, 24, 4).

    On stance frames (:func:`stance_frames`) the planted soles are also kept flat (the toes
    bend at the toe joint when only they are planted): a foot standing on the floor in the
    source stands flat on it in SMPL, whatever the two skeletons' ankle-to-toe geometry.
    """
    from ..feet import sole_points
    import torch

    from ..rotations import axis_angle_to_matrix_t

    sk = smpl_skeleton()
    root0, local0 = _init_pose(targets, weights)
    aa0 = quat_to_axis_angle(matrix_to_quat(local0))
    dtype = torch.float64
    tgt = torch.tensor(targets, dtype=dtype)
    pos_mask = np.array([n in _POSITION_JOINTS for n in SMPL_JOINTS]) * weights
    w = torch.tensor(pos_mask, dtype=dtype)[None, :, None]
    pairs = _direction_pairs(weights)
    pair_w = torch.tensor([pw for _, _, pw in pairs], dtype=dtype)

    def unit(v):
        return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-9)

    tgt_dirs = torch.stack([unit(tgt[:, b] - _point(tgt, a)) for a, b, _ in pairs], 1) if pairs else None
    root = torch.tensor(root0, dtype=dtype, requires_grad=True)
    aa = torch.tensor(aa0, dtype=dtype, requires_grad=True)
    offsets = torch.tensor(np.array(sk.offsets), dtype=dtype)
    cont = torch.tensor(~seg_start[1:], dtype=dtype)[:, None, None, None]  # 1 where t-1 -> t is in-clip
    n = targets.shape[0]
    wsum = max(float(pos_mask.sum()), 1e-9) * n
    dsum = max(float(pair_w.sum()), 1e-9) * n
    reg_scale = torch.tensor(_REG_SCALE, dtype=dtype)[None]
    stance = torch.tensor(stance_frames(targets, seg_start), dtype=dtype)  # (N, 4)
    soles = sole_points(sk)
    flat_bodies = [_J[n] for n in ("left_ankle", "left_foot", "right_ankle", "right_foot")]
    sole_c = [torch.tensor(soles[n], dtype=dtype) for n in ("left_ankle", "left_foot", "right_ankle", "right_foot")]
    n_stance = max(float(stance.sum()), 1.0)

    def loss_fn():
        rot = axis_angle_to_matrix_t(aa)
        pos, glob = fk_torch(sk, root, rot, offsets)
        data = (w * (pos - tgt) ** 2).sum() / wsum
        if pairs:
            dirs = torch.stack([unit(pos[:, b] - _point(pos, a)) for a, b, _ in pairs], 1)
            data = data + DIRECTION_WEIGHT * (pair_w[None, :, None] * (dirs - tgt_dirs) ** 2).sum() / dsum
        r = reg * (reg_scale * aa ** 2).sum() / (n * 23)
        s = 0.0
        if n > 1:
            s = smooth * (cont * (rot[1:, 1:] - rot[:-1, 1:]) ** 2).sum() / (n * 23)
        flat = 0.0
        for k in range(4):
            z = (glob[:, flat_bodies[k]] @ sole_c[k].T)[:, 2, :]  # (N, 4) corner heights relative to the body
            flat = flat + (stance[:, k] * ((z - z.mean(-1, keepdim=True)) ** 2).sum(-1)).sum()
        return data + r + s + FLAT_FOOT_WEIGHT * flat / n_stance

    if iters > 0:
        opt = torch.optim.LBFGS([root, aa], lr=1.0, max_iter=iters, history_size=20,
                                tolerance_grad=1e-10, tolerance_change=1e-14, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = loss_fn()
            loss.backward()
            return loss

        opt.step(closure)
    with torch.no_grad():
        rot = axis_angle_to_matrix_t(aa).numpy()
    return root.detach().numpy(), matrix_to_quat(rot)


def retarget_many(clips: Sequence[Mapping], *, iters: int = 150, reg: float = 1e-4, smooth: float = 1e-3,
                  center_xy: bool = True, ground: bool = True) -> list[tuple[Motion, FitReport]]:
    """Fit several clips in one batch.

    Each clip is a mapping with ``targets`` (T, 24, 3) world metres, ``weights`` (24,),
    ``direct`` (24,) bool (joints the error is reported over), ``fps``, ``name`` and
    optional ``meta``. Returns one ``(Motion at 30 fps, FitReport)`` per clip.
    """
    import torch

    torch.set_num_threads(1)
    smpl_leg = _smpl_leg_length()
    prepared = []
    for c in clips:
        name = str(c.get("name", ""))
        tg = np.asarray(c["targets"], dtype=np.float64)
        if tg.ndim != 3 or tg.shape[1:] != (len(SMPL_JOINTS), 3) or tg.shape[0] == 0:
            raise MotionError(f"{name}: targets must have shape (T>0, 24, 3), got {tg.shape}")
        if not np.all(np.isfinite(tg)):
            raise MotionError(f"{name}: targets hold NaN or infinite values")
        wt = np.asarray(c["weights"], dtype=np.float64)
        tg = resample_positions(tg, float(c["fps"]), CANONICAL_FPS)
        src = tg
        scale = smpl_leg / max(_leg_length(src, wt), 1e-9)
        for _ in range(2):  # lowering the feet lengthens the source legs: rescale once more
            tg = lower_feet_to_soles(src * scale, wt)
            scale *= smpl_leg / max(_leg_length(tg, wt), 1e-9)
        tg = lower_feet_to_soles(src * scale, wt)
        if center_xy:
            ref = tg[0, 0] if wt[0] > 0 else 0.5 * (tg[0, _J["left_hip"]] + tg[0, _J["right_hip"]])
            tg = tg - np.array([ref[0], ref[1], 0.0])
        tg = calibrate_foot_pitch(tg, wt)
        prepared.append((name, tg, wt, np.asarray(c.get("direct", wt > 0), dtype=bool), scale,
                         dict(c.get("meta", {}))))
    weights = np.max(np.stack([p[2] for p in prepared]), axis=0) if len(prepared) > 1 else prepared[0][2]
    if any(not np.allclose(p[2], weights) for p in prepared):
        # different weightings in one batch: fit separately
        out = []
        for c in clips:
            out.extend(retarget_many([c], iters=iters, reg=reg, smooth=smooth, center_xy=center_xy, ground=ground))
        return out
    targets = np.concatenate([p[1] for p in prepared])
    seg_start = np.zeros(targets.shape[0], dtype=bool)
    lengths = [p[1].shape[0] for p in prepared]
    seg_start[np.cumsum([0] + lengths[:-1])] = True
    root, quats = _fit(targets, weights, seg_start, iters, reg, smooth)
    sk = smpl_skeleton()
    results = []
    start = 0
    for (name, tg, wt, direct, scale, meta), n in zip(prepared, lengths):
        r, q = root[start:start + n], quats[start:start + n]
        start += n
        pos, glob = fk(sk, r, q)
        by_pos = direct & np.array([j in _POSITION_JOINTS for j in SMPL_JOINTS])
        err = np.linalg.norm(pos[:, by_pos] - tg[:, by_pos], axis=-1)
        dir_err = np.degrees(direction_errors(pos, tg, wt * direct))
        dir_mean = float(dir_err.mean()) if dir_err.size else 0.0
        shift = ground_offset(pos, glob, stance_frames(tg, _first(n))[:, ::2].any(1)) if ground else 0.0
        r = r + np.array([0.0, 0.0, shift])
        meta = {**meta, "fit_error_mean_m": float(err.mean()), "fit_error_max_m": float(err.max()),
                "fit_direction_error_deg": dir_mean, "retarget_scale": float(scale)}
        motion = Motion(sk, CANONICAL_FPS, r, q, name=name, meta=meta)
        results.append((motion, FitReport(name, n, n / CANONICAL_FPS, float(err.mean()), float(err.max()),
                                          float(scale), float(shift), dir_mean)))
    return results


def retarget_positions(targets: np.ndarray, weights: np.ndarray, fps: float, name: str = "",
                       direct: np.ndarray | None = None, meta: Mapping | None = None,
                       **kw) -> tuple[Motion, FitReport]:
    """Fit one clip (see :func:`retarget_many`)."""
    clip = {"targets": targets, "weights": weights, "fps": fps, "name": name, "meta": meta or {}}
    if direct is not None:
        clip["direct"] = direct
    return retarget_many([clip], **kw)[0]
