"""The SMPL humanoid embodiment: a capsule body built in code from :func:`smpl_skeleton`.

Model (one rigid body per SMPL joint, named after it; the pelvis is the root)
-----------------------------------------------------------------------------
* The pelvis carries a free joint (``root``); every other body sits at its
  skeleton offset, frame aligned with the world in the rest (T-) pose, and
  carries three hinges about its own x, y and z axes.
* **Hinge order.** MuJoCo composes a body's hinges left to right, so a joint
  with order ``"yxz"`` has ``R_local = Ry(q0) @ Rx(q1) @ Rz(q2)`` (intrinsic).
  The order is chosen per joint (:data:`HINGE_ORDER`) so that the middle
  angle, whose +-90 deg is the gimbal lock, is a small-range axis: legs,
  spine, neck and head ``"yxz"`` (flexion first, twist last); collars and
  shoulders ``"xyz"`` (lock only at +-90 deg upper-arm twist, never with the
  arm hanging, forward or raised); elbows ``"zxy"``; wrists and hands
  ``"xzy"``. :meth:`SMPLEmbodiment.motion_to_qpos` inverts it exactly.
* **DoF layout.** ``qpos = [root xyz (3), root quat w,x,y,z (4), 69 hinge
  angles]``, ``qvel = [root linear (world) 3, root angular (local) 3, 69]``;
  hinges, actuators and :attr:`joint_names` (``"<joint>_<axis>"``) share one
  order: MuJoCo's depth-first body order (:attr:`body_names`), then the joint's
  hinge order. :attr:`dof_slices` maps each skeleton joint to its qpos slice.
* **Shapes and mass.** Capsules for limbs and torso, a sphere for the head,
  boxes with flat soles for feet and toes; masses from ``density`` (1000
  kg/m^3 gives about 71 kg). Inertias are computed analytically and written
  explicitly to both the MJCF and the URDF.
* **Feet.** The sole boxes of :mod:`physmodpo_core.feet` (heel+midfoot on the
  ankle body, toes on the foot body), whose bottoms lie on one plane in the rest
  pose; the data pipeline grounds clips with the same boxes
  (:func:`physmodpo_core.data.retarget.ground_offset`), so the rest pose stands
  exactly on z = 0. :attr:`standing_root_height` is the pelvis height that puts
  that plane on the floor.
* **Actuators.** One motor per hinge, gear 1, ``ctrl`` in Nm clipped to
  ``+-torque_limits`` (PHC-like, :data:`TORQUE_LIMITS` times ``torque_scale``).
* **Contacts.** Excluded: parent-child, grandparent-grandchild and sibling body
  pairs, except the left/right mirror siblings (thighs touch each other).
  Contacts between the two legs (any of hip, knee, ankle, foot against any of the
  other side's) yield like flesh: in MuJoCo their impedance (``solimp``) rises from 0
  at touching to 0.95, MuJoCo's default for every other contact, at
  ``leg_contact_depth`` (10 cm) of penetration, steeply near the end
  (:data:`LEG_CONTACT_SOLIMP`). The capsules are thicker than captured legs: the
  test clips put them into each other on half their frames, on 23% by more than 1 cm
  and by up to 10 cm, and a hard contact's first impulse stopped a running
  clip's swinging leg within a frame. Hip adduction at the full 300 N m on both
  sides presses them 10 cm into each other, not through. PyBullet cannot soften one
  pair of links, so there the two legs pass through each other
  (``pybullet_leg_contacts`` keeps them hard instead): nearer to MuJoCo's flesh, whose
  force stays under 5% of a hard contact's to 4 cm, than hard contacts are. With hard
  ones, which push a swinging foot off the other leg, PyBullet held 20 of the 44 test
  clips reactively and 2 of the 15 walks; with none, 25 and 6 (at 10 solver iterations;
  at 50, the default now, 30 and 10; MuJoCo: 33 and 13).
* **PyBullet.** :meth:`SMPLEmbodiment.load_pybullet` loads the same model
  from a generated URDF (three revolute joints per SMPL joint with 1 g dummy
  links between them), in MuJoCo's qpos layout through
  :meth:`pybullet_set_qpos` / :meth:`pybullet_get_state`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from physmodpo_core import hookimpl
from physmodpo_core.feet import ANKLE_SOLE_HEIGHT, foot_boxes, sole_points

from ._pybullet import PyBulletAccess

__all__ = ["SMPLParams", "SMPLEmbodiment", "HINGE_ORDER", "JOINT_RANGES", "TORQUE_LIMITS", "LEG_CONTACT_SOLIMP",
           "physmodpo_register_embodiments"]


@dataclass
class SMPLParams:
    """Physical parameters of the SMPL humanoid.

    Attributes:
        density: body density, kg/m^3 (1000 gives about 71 kg).
        torque_scale: multiplies every entry of :data:`TORQUE_LIMITS`.
        joint_damping: viscous damping of every hinge, N m s / rad.
        armature: rotor inertia added to every hinge, kg m^2 (MuJoCo; PyBullet has none, see
            ``pybullet_rotors``).
        floor_friction: sliding friction of floor and body contacts.
        timestep: simulation step, seconds (trackers usually override it).
        limit_margin: radians added at both ends of every joint range.
        leg_contact_depth: contacts between the two legs yield like flesh until this much
            penetration, m (MuJoCo; 0 = hard, like every other contact). See the module docstring.
        pybullet_leg_contacts: in PyBullet, which cannot soften them, the two legs' links collide
            with each other (as hard contacts) only when this is set or ``leg_contact_depth`` is 0;
            by default they pass through each other there. See the module docstring.
        pybullet_rotors: comma-separated joints (``ankle`` for both sides, or ``left_ankle``) whose
            hinges get rotors in PyBullet in place of the armature it lacks ("" = none; see
            :mod:`._urdf_builder`). The distal links (0.1 to 1.4 kg) need it most: without it, in
            the rest pose, the toes' and hands' hinges are 50 to 500 times lighter there than in
            MuJoCo, the ankles' and wrists' 2 to 80 times.
    """

    density: float = 1000.0
    torque_scale: float = 1.0
    joint_damping: float = 2.0
    armature: float = 0.02
    floor_friction: float = 1.0
    timestep: float = 0.002
    limit_margin: float = 0.0
    leg_contact_depth: float = 0.1
    pybullet_leg_contacts: bool = False
    pybullet_rotors: str = "ankle,foot,wrist,hand"

    def __post_init__(self):
        if not 0.0 <= self.leg_contact_depth <= 0.2:
            raise ValueError(f"leg_contact_depth must be in [0, 0.2] m, got {self.leg_contact_depth}")
        if not isinstance(self.pybullet_rotors, str):
            raise ValueError(f"pybullet_rotors must be a comma-separated string of joint names, "
                             f"got {self.pybullet_rotors!r}")

    def rotor_links(self, joint_names) -> frozenset:
        """The links :attr:`pybullet_rotors` names, among ``joint_names``."""
        out = set()
        for key in (k.strip() for k in self.pybullet_rotors.split(",")):
            if not key:
                continue
            hit = [n for n in joint_names if n != "pelvis" and (n == key or n in (f"left_{key}", f"right_{key}"))]
            if not hit:
                raise ValueError(f"pybullet_rotors: no joint named {key!r} (or left_/right_{key})")
            out.update(hit)
        return frozenset(out)


#: Hinge order per joint (see the module docstring).
HINGE_ORDER: dict[str, str] = {}
for _j in ("hip", "knee", "ankle", "foot"):
    HINGE_ORDER[f"left_{_j}"] = HINGE_ORDER[f"right_{_j}"] = "yxz"
for _j in ("spine1", "spine2", "spine3", "neck", "head"):
    HINGE_ORDER[_j] = "yxz"
for _j, _o in (("collar", "xyz"), ("shoulder", "xyz"), ("elbow", "zxy"), ("wrist", "xzy"), ("hand", "xzy")):
    HINGE_ORDER[f"left_{_j}"] = HINGE_ORDER[f"right_{_j}"] = _o

_PI = np.pi
#: Joint ranges (radians) per axis for the centre line and the LEFT side; the right side mirrors
#: them through the sagittal plane (x and z ranges negated and swapped, y kept).
#: Signs, in the world-aligned joint frame: for the legs, y < 0 swings the limb forward (hip
#: flexion), knee y > 0 flexes the knee, ankle y > 0 points the toes down, left hip x > 0 abducts;
#: spine/neck/head y > 0 bends forward; left shoulder x < 0 lowers the arm from the T-pose, left
#: shoulder/elbow z < 0 swings the upper arm / forearm forward. Middle-axis ranges stay inside
#: (-pi/2, pi/2). Ranges are generous: they are meant to contain real mocap, not to model a
#: comfortable range of motion.
JOINT_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "left_hip": {"x": (-1.0, 1.5), "y": (-2.7, 1.2), "z": (-1.3, 1.3)},
    "left_knee": {"x": (-0.9, 0.9), "y": (-0.3, 3.1), "z": (-1.2, 1.2)},
    "left_ankle": {"x": (-0.8, 0.8), "y": (-1.1, 1.8), "z": (-1.2, 1.2)},
    "left_foot": {"x": (-0.6, 0.6), "y": (-1.3, 0.8), "z": (-0.6, 0.6)},
    "spine1": {"x": (-0.9, 0.9), "y": (-0.9, 1.4), "z": (-0.9, 0.9)},
    "spine2": {"x": (-0.9, 0.9), "y": (-0.9, 1.4), "z": (-1.0, 1.0)},
    "spine3": {"x": (-0.9, 0.9), "y": (-0.9, 1.4), "z": (-1.1, 1.1)},
    "neck": {"x": (-1.0, 1.0), "y": (-1.1, 1.3), "z": (-1.3, 1.3)},
    "head": {"x": (-1.0, 1.0), "y": (-1.1, 1.1), "z": (-1.2, 1.2)},
    "left_collar": {"x": (-1.0, 1.0), "y": (-1.0, 1.0), "z": (-1.0, 1.0)},
    "left_shoulder": {"x": (-2.6, 2.6), "y": (-1.55, 1.55), "z": (-2.8, 1.8)},
    "left_elbow": {"x": (-1.0, 1.0), "y": (-2.2, 2.2), "z": (-2.9, 0.3)},
    "left_wrist": {"x": (-1.6, 1.6), "y": (-1.6, 1.6), "z": (-1.0, 1.0)},
    "left_hand": {"x": (-1.2, 1.2), "y": (-1.0, 1.0), "z": (-0.9, 0.9)},
}

#: MuJoCo ``solimp`` of a contact between the two legs, without its width (``leg_contact_depth``):
#: impedance from 0 to 0.95, midpoint 0.8 of the width, power 4. It stays under 0.05 to 4 cm,
#: 0.24 at 6 cm, 0.76 at 8 cm (with a 10 cm width); the spring-damper is MuJoCo's default.
LEG_CONTACT_SOLIMP = (0.0, 0.95, 0.8, 4.0)

#: Actuator torque limits (N m) per joint, all three hinges (PHC-like magnitudes).
TORQUE_LIMITS: dict[str, float] = {
    "hip": 300.0, "knee": 300.0, "ankle": 150.0, "foot": 50.0,
    "spine1": 300.0, "spine2": 300.0, "spine3": 300.0, "neck": 100.0, "head": 60.0,
    "collar": 150.0, "shoulder": 150.0, "elbow": 100.0, "wrist": 30.0, "hand": 15.0,
}


def _side_free(name: str) -> str:
    return name.split("_", 1)[1] if name.startswith(("left_", "right_")) else name


def _range(joint: str, axis: str) -> tuple[float, float]:
    if joint.startswith("right_"):
        lo, hi = JOINT_RANGES["left_" + joint[6:]][axis]
        return (lo, hi) if axis == "y" else (-hi, -lo)
    return JOINT_RANGES[joint][axis]


def _geoms(skel):
    """Per joint: the primitive shapes of its body, in the body frame (world-aligned at rest)."""
    from ._model import Geom

    rest = skel.rest_positions()
    j = {n: i for i, n in enumerate(skel.joint_names)}

    def rel(a: str, b: str) -> np.ndarray:
        return rest[j[b]] - rest[j[a]]

    def seg(a: str, b: str, r: float, f0: float, f1: float) -> Geom:
        d = rel(a, b)
        return Geom("capsule", (r,), p0=tuple(f0 * d), p1=tuple(f1 * d))

    out: dict[str, list] = {n: [] for n in skel.joint_names}
    hips = 0.5 * (rel("pelvis", "left_hip") + rel("pelvis", "right_hip"))
    out["pelvis"] = [Geom("capsule", (0.1,), p0=(-0.015, 0.06, hips[2] + 0.04),
                          p1=(-0.015, -0.06, hips[2] + 0.04))]
    out["spine1"] = [seg("spine1", "spine2", 0.09, 0.1, 0.9)]
    out["spine2"] = [seg("spine2", "spine3", 0.1, 0.0, 1.0)]
    chest = rel("spine3", "neck")
    out["spine3"] = [seg("spine3", "neck", 0.1, 0.15, 0.6),
                     Geom("capsule", (0.085,), p0=(chest[0] * 0.5 - 0.005, 0.075, chest[2] * 0.5),
                          p1=(chest[0] * 0.5 - 0.005, -0.075, chest[2] * 0.5))]
    out["neck"] = [seg("neck", "head", 0.05, 0.0, 0.8)]
    out["head"] = [Geom("sphere", (0.1,), pos=(0.03, 0.0, 0.09))]
    for s in ("left", "right"):
        out[f"{s}_hip"] = [seg(f"{s}_hip", f"{s}_knee", 0.072, 0.14, 0.92)]
        out[f"{s}_knee"] = [seg(f"{s}_knee", f"{s}_ankle", 0.052, 0.06, 0.88)]
        out[f"{s}_collar"] = [seg(f"{s}_collar", f"{s}_shoulder", 0.045, 0.25, 0.85)]
        out[f"{s}_shoulder"] = [seg(f"{s}_shoulder", f"{s}_elbow", 0.045, 0.1, 0.9)]
        out[f"{s}_elbow"] = [seg(f"{s}_elbow", f"{s}_wrist", 0.037, 0.08, 0.92)]
        out[f"{s}_wrist"] = [seg(f"{s}_wrist", f"{s}_hand", 0.03, 0.2, 0.85)]
        hand_dir = rel(f"{s}_wrist", f"{s}_hand")
        hand_dir = hand_dir / np.linalg.norm(hand_dir)
        out[f"{s}_hand"] = [Geom("capsule", (0.022,), p0=tuple(0.01 * hand_dir), p1=tuple(0.07 * hand_dir))]
    for name, (centre, half, yaw) in foot_boxes(skel).items():
        quat = (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))
        out[name] = [Geom("box", tuple(float(v) for v in half), pos=tuple(float(v) for v in centre), quat=quat)]
    return out


def _mirror_pair(a: str, b: str) -> bool:
    return ({a[:5], b[:6]} == {"left_", "right_"} or {a[:6], b[:5]} == {"right_", "left_"}) and \
        _side_free(a) == _side_free(b)


class SMPLEmbodiment(PyBulletAccess):
    """The SMPL humanoid in MuJoCo and PyBullet (see the module docstring for the model).

    Attributes (beyond the :class:`~physmodpo_core.interfaces.Embodiment` protocol):
        params: the :class:`SMPLParams` it was built with.
        body_names: MuJoCo body names in body order (world excluded), = skeleton joints, DFS order.
        body_of_joint: skeleton joint name -> body name (identity here).
        hinge_order: skeleton joint name -> its hinge order string (root excluded).
        dof_slices: skeleton joint name -> slice of qpos holding its angles (root: ``slice(0, 7)``).
        joint_limits: (nu, 2) hinge ranges, radians, in :attr:`joint_names` order.
        torque_limits: (nu,) actuator limits, N m, same order (ctrl is clipped to +-these).
        pd_gains: ``(kp (nu,), kd (nu,))`` suggested PD gains (kp = 2 * torque limit per rad, kd = kp / 10).
        standing_root_height: pelvis height (m) at which the rest pose's soles lie on z = 0.
        sole_points: foot body name -> (4, 3) sole box corners in that body's frame.
        nq, nv, nu: MuJoCo sizes (76, 75, 69).
    """

    name = "smpl"

    def __init__(self, params: SMPLParams | None = None) -> None:
        from physmodpo_core.skeleton import smpl_skeleton

        from ._model import BodyModel, Hinge, Link

        self.params = params or SMPLParams()
        p = self.params
        self.skeleton = smpl_skeleton()
        skel = self.skeleton
        rest = skel.rest_positions()
        jx = {n: i for i, n in enumerate(skel.joint_names)}
        sole_z = float(min(rest[jx["left_ankle"], 2], rest[jx["right_ankle"], 2]) - ANKLE_SOLE_HEIGHT)
        self.standing_root_height = -sole_z
        geoms = _geoms(skel)
        links = []
        for i, n in enumerate(skel.joint_names):
            hinges = ()
            if i > 0:
                tau = TORQUE_LIMITS[_side_free(n)] * p.torque_scale
                hinges = tuple(
                    Hinge(f"{n}_{a}", a, (_range(n, a)[0] - p.limit_margin, _range(n, a)[1] + p.limit_margin),
                          tau, p.joint_damping, p.armature)
                    for a in HINGE_ORDER[n])
            links.append(Link(n, skel.parents[i], tuple(float(v) for v in skel.offsets[i]), tuple(geoms[n]), hinges))
        exclude = set()
        par = skel.parents
        for i in range(1, skel.n_joints):
            exclude.add((par[i], i))
            if par[par[i]] >= 0:
                exclude.add((par[par[i]], i))
            for k in range(1, i):
                if par[k] == par[i] and not _mirror_pair(skel.joint_names[k], skel.joint_names[i]):
                    exclude.add((k, i))
        soft = {}
        if p.leg_contact_depth > 0:
            legs = ("hip", "knee", "ankle", "foot")
            lo, hi, mid, power = LEG_CONTACT_SOLIMP
            soft = {"soft_pairs": tuple((f"left_{a}", f"right_{b}") for a in legs for b in legs),
                    "soft_solimp": (lo, hi, p.leg_contact_depth, mid, power)}
        self.model = BodyModel("smpl", tuple(links), p.density, p.floor_friction, p.timestep,
                               self.standing_root_height,
                               tuple((skel.joint_names[a], skel.joint_names[b]) for a, b in sorted(exclude)), **soft)
        order = self.model.dfs_order()
        self.body_names = tuple(skel.joint_names[i] for i in order)
        self.body_of_joint = {n: n for n in skel.joint_names}
        self.keypoints = {n: n for n in skel.joint_names}
        self.hinge_order = {n: HINGE_ORDER[n] for n in skel.joint_names[1:]}
        names, slices, hinges = [], {"pelvis": slice(0, 7)}, []
        for i in order[1:]:
            slices[skel.joint_names[i]] = slice(7 + len(names), 10 + len(names))
            for h in self.model.links[i].hinges:
                names.append(h.name)
                hinges.append(h)
        self.joint_names = tuple(names)
        self.dof_slices = slices
        # joints grouped by hinge order: one Euler conversion per group instead of one per joint
        groups: dict = {}
        for j, n in enumerate(skel.joint_names[1:], start=1):
            groups.setdefault(self.hinge_order[n], []).append((j, list(range(slices[n].start, slices[n].stop))))
        self._order_groups = [(o, np.array([j for j, _ in g]), np.array([c for _, c in g])) for o, g in groups.items()]
        self.joint_limits = np.array([h.range for h in hinges])
        self.torque_limits = np.array([h.torque for h in hinges])
        kp = 2.0 * self.torque_limits
        self.pd_gains = (kp, kp / 10.0)
        self.nu = len(names)
        self.nq, self.nv = 7 + self.nu, 6 + self.nu
        self.feet = ("left_ankle", "left_foot", "right_ankle", "right_foot")
        self.end_effectors = ("head", "left_hand", "right_hand", "left_foot", "right_foot")
        inert = self.model.inertials()
        self.body_masses = {l.name: m[0] for l, m in zip(self.model.links, inert)}
        self.total_mass = float(sum(self.body_masses.values()))
        self.sole_points = sole_points(skel)
        from ._urdf_builder import rotor_inertias

        #: links that get rotors in PyBullet (:attr:`SMPLParams.pybullet_rotors`), and the rotors'
        #: inertias by the name of their link's last hinge (kg m^2, the same about every axis; see
        #: ``_urdf_builder``)
        self.pybullet_rotor_links = p.rotor_links(skel.joint_names)
        self.pybullet_rotor_inertias = rotor_inertias(self.model, self.pybullet_rotor_links)
        self._pb_layouts: dict[tuple[int, int], object] = {}

    # ------------------------------------------------------------------ models
    @cached_property
    def _mjcf(self) -> str:
        from ._mjcf_builder import build_mjcf

        return build_mjcf(self.model)

    def mjcf(self) -> str:
        """The MJCF XML of the body standing on a floor plane (rest pose at :attr:`standing_root_height`)."""
        return self._mjcf

    def urdf(self) -> str:
        """The URDF XML that :meth:`load_pybullet` loads (body only)."""
        from ._urdf_builder import build_urdf

        return build_urdf(self.model, rotors=self.pybullet_rotor_inertias)

    def mujoco_model(self):
        """A fresh ``mujoco.MjModel`` compiled from :meth:`mjcf`."""
        import mujoco

        return mujoco.MjModel.from_xml_string(self.mjcf())

    def rest_qpos(self) -> np.ndarray:
        """The standing rest (T-) pose: pelvis at :attr:`standing_root_height`, all hinges 0."""
        q = np.zeros(self.nq)
        q[2] = self.standing_root_height
        q[3] = 1.0
        return q

    # ------------------------------------------------------------------ pybullet
    def load_pybullet(self, client: int, *, floor: bool = True, configure_world: bool = True) -> int:
        """Load the same body into PyBullet client ``client``; returns the body id.

        The body stands in the rest pose with its default velocity motors off
        (joints passive until torques are applied with ``TORQUE_CONTROL``).
        ``floor`` adds a plane; ``configure_world`` sets gravity and the time
        step to :attr:`SMPLParams.timestep`. Joint ``k`` of the MuJoCo layout is
        PyBullet joint :meth:`pybullet_joint_indices` ``[k]``.
        """
        from ._urdf_builder import load_into_pybullet

        body, layout = load_into_pybullet(client, self.model, list(self.joint_names), floor=floor,
                                          configure_world=configure_world, rotors=self.pybullet_rotor_inertias,
                                          soft_pairs_collide=self.params.pybullet_leg_contacts)
        self._pb_layouts[(client, body)] = layout
        return body

    def pybullet_link_indices(self, client: int, body: int) -> dict[str, int]:
        """Body name -> PyBullet link index (-1 for the pelvis base)."""
        lay = self._layout(client, body)
        return {l.name: i for l, i in zip(self.model.links, lay.link_indices)}

    # ------------------------------------------------------------------ motions
    def _check_skeleton(self, motion) -> None:
        if not motion.skeleton.same_as(self.skeleton):
            raise ValueError(f"motion {motion.name!r} is on skeleton {motion.skeleton.name!r}, "
                             f"not the SMPL skeleton; retarget it first")

    def motion_to_qpos(self, motion) -> np.ndarray:
        """MuJoCo qpos (T, 76) of an SMPL motion (exact: FK of the result equals ``motion.positions``).

        Angles are the intrinsic Euler angles of each local rotation in the
        joint's :attr:`hinge_order`; first/last angle in (-pi, pi], middle in
        [-pi/2, pi/2]. They are not clipped to :attr:`joint_limits`.
        """
        from physmodpo_core.rotations import quat_canonical, quat_to_matrix

        from physmodpo_core.rotations import matrix_to_euler

        self._check_skeleton(motion)
        rot = quat_to_matrix(motion.rotations)
        qpos = np.zeros((motion.n_frames, self.nq))
        qpos[:, :3] = motion.root_pos
        qpos[:, 3:7] = quat_canonical(motion.rotations[:, 0])
        for order, joints, cols in self._order_groups:
            qpos[:, cols] = matrix_to_euler(rot[:, joints], order)
        return qpos

    def qpos_to_motion(self, qpos, fps: float):
        """Inverse of :meth:`motion_to_qpos`: (T, 76) or (76,) qpos to an SMPL :class:`Motion`."""
        from physmodpo_core.rotations import matrix_to_quat, quat_normalize
        from physmodpo_core.types import Motion

        from physmodpo_core.rotations import euler_to_matrix

        qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
        if qpos.shape[1] != self.nq:
            raise ValueError(f"qpos must have {self.nq} columns, got {qpos.shape}")
        rot = np.zeros((qpos.shape[0], self.skeleton.n_joints, 4))
        rot[:, 0] = quat_normalize(qpos[:, 3:7])
        for order, joints, cols in self._order_groups:
            rot[:, joints] = matrix_to_quat(euler_to_matrix(qpos[:, cols], order))
        return Motion(self.skeleton, fps, qpos[:, :3], rot)

    def retarget(self, motion):
        """Identity for SMPL motions (raises ``ValueError`` for another skeleton)."""
        self._check_skeleton(motion)
        return motion

    def limit_violation(self, qpos) -> np.ndarray:
        """(T, nu) radians by which each hinge angle lies outside :attr:`joint_limits` (0 inside)."""
        q = np.atleast_2d(np.asarray(qpos, dtype=np.float64))[:, 7:]
        lo, hi = self.joint_limits[:, 0], self.joint_limits[:, 1]
        return np.maximum(lo - q, 0.0) + np.maximum(q - hi, 0.0)


@hookimpl
def physmodpo_register_embodiments(register):
    register("smpl", factory="physmodpo_plugins.embodiments.smpl:SMPLEmbodiment", params=SMPLParams,
             summary="SMPL 24-joint capsule humanoid (free root + 69 hinges), MuJoCo MJCF and PyBullet URDF")
