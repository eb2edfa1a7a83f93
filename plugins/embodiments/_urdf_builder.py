"""Write a :class:`~._model.BodyModel` as URDF and load it into PyBullet with MuJoCo's qpos layout.

Each link with ``n`` hinges becomes ``n`` revolute joints in a chain: the first
one sits at the link's offset in its parent, the others at the same point,
with ``n - 1`` near-massless dummy links (``<link>__<axis>``, 1 g, no
shapes) between them. The composition order is therefore the MJCF's:
``R = R(h0) @ R(h1) @ R(h2)``. Masses, centres of mass and principal
inertias are the analytic ones of :meth:`BodyModel.inertials`, written to the
file and loaded with ``URDF_USE_INERTIA_FROM_FILE``.

Conventions of the helpers below:

* ``qpos`` is MuJoCo's: ``[root xyz, root quat (w, x, y, z), hinge angles in
  actuator order]``; ``qvel`` is ``[root linear velocity of the body origin
  (world), root angular velocity (root frame), hinge rates]``.
* PyBullet's base pose is that of the base *inertial* frame; the helpers
  convert, so callers only ever see the pelvis link frame.

Rotors (``rotors``, inertia per hinge name from :func:`rotor_inertias`): PyBullet
has no joint armature. A rotor stands in for it: a rotational inertia equal about
every axis (a sphere's: it adds no gyroscopic torque; a disc spinning about the
hinge axis made the passive body gain energy in PyBullet until it flew off)
added to the inertia of the link the hinge moves. Their sizes make PyBullet's
joint-space inertia on the named links' hinges, in the rest pose, equal MuJoCo's
with its armature: the SMPL default gives the toes and hands 0.02 kg m^2 each,
which their ankles and wrists turn with too. A rotor is a body, so unlike
MuJoCo's armature it also adds to the joint-space inertia of every hinge above it
and to their couplings: with the defaults those hinges get 0.02 to 0.04 kg m^2
more than the bare body, where MuJoCo's armature gives each of them 0.02.

Differences from MuJoCo that remain (documented):
PyBullet has no joint armature beyond those rotors, and the URDF's joint damping
is 0 (see :func:`build_urdf`), so the passive PyBullet body is livelier than the
MuJoCo one (damping 2 N m s/rad, armature 0.02 kg m^2 by default); the dummy
links' ``DUMMY_MASS`` (1 g each) is taken out of their link's mass, so the
totals are equal, the mass distribution differs by grams; Bullet contacts are
rigid, MuJoCo's soft.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import numpy as np

from physmodpo_core.rotations import matrix_to_euler

from ._model import BodyModel, _frame_z_to, fmt

__all__ = ["build_urdf", "PyBulletLayout", "load_into_pybullet", "set_qpos", "get_state", "link_frames",
           "DUMMY_MASS", "rotor_inertias"]

#: Mass (kg) and inertia (kg m^2) of each dummy link between stacked hinges.
DUMMY_MASS = 1e-3
DUMMY_INERTIA = 1e-6

_AXIS_VEC = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _rpy(rot: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw of a rotation: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    yaw, pitch, roll = matrix_to_euler(rot, "zyx")
    return np.array([roll, pitch, yaw])


def _shape_xml(g) -> tuple[str, str]:
    """(origin element, geometry element) of a geom."""
    if g.kind == "capsule":
        p0, p1 = np.asarray(g.p0, float), np.asarray(g.p1, float)
        rot = _frame_z_to(p1 - p0)
        origin = f'<origin xyz="{fmt(0.5 * (p0 + p1))}" rpy="{fmt(_rpy(rot))}"/>'
        geom = f'<capsule radius="{fmt(g.size[0])}" length="{fmt(np.linalg.norm(p1 - p0))}"/>'
    elif g.kind == "sphere":
        origin = f'<origin xyz="{fmt(g.pos)}" rpy="0 0 0"/>'
        geom = f'<sphere radius="{fmt(g.size[0])}"/>'
    elif g.kind == "box":
        from physmodpo_core.rotations import quat_to_matrix

        origin = f'<origin xyz="{fmt(g.pos)}" rpy="{fmt(_rpy(quat_to_matrix(g.quat)))}"/>'
        geom = f'<box size="{fmt(2.0 * np.asarray(g.size))}"/>'
    else:
        raise ValueError(f"unknown geom kind {g.kind!r}")
    return origin, geom


def rotor_inertias(model: BodyModel, rotors) -> dict[str, float]:
    """Rotor inertia (kg m^2, the same about every axis) of each link in ``rotors``, keyed by its last
    hinge's name, sized so that in the rest pose PyBullet's joint-space inertia on each of those links'
    hinges exceeds the body's own by the hinge's armature.

    A link's rotor turns with every hinge from the link's up, and adds its inertia to each of their
    diagonal entries. The sizes are the non-negative least-squares fit of the named links' hinges'
    entries to their armatures: exact when a link's hinges share one armature, and the links above
    it need no more than it gives them (then only the lowest link of each chain named gets a rotor).
    """
    from scipy.optimize import nnls

    names = {l.name for l in model.links}
    unknown = sorted(set(rotors) - names)
    if unknown:
        raise ValueError(f"rotors: no link named {unknown[0]!r}")
    links = [l for l in model.links if l.name in rotors and l.hinges]
    if not links:
        return {}
    hinges = [h for l in links for h in l.hinges]
    row = {h.name: i for i, h in enumerate(hinges)}
    a = np.zeros((len(hinges), len(links)))  # a[i, j]: hinge i's diagonal entry per unit of link j's rotor
    for j, link in enumerate(links):
        k = model.links.index(link)
        while k >= 0:
            for h in model.links[k].hinges:
                if h.name in row:
                    a[row[h.name], j] = 1.0
            k = model.links[k].parent
    sizes, _ = nnls(a, np.array([h.armature for h in hinges]))
    sizes[sizes < 1e-9 * max(float(sizes.max()), 1e-300)] = 0.0  # (the solver's round-off, not rotors)
    return {l.hinges[-1].name: float(r) for l, r in zip(links, sizes)}


def build_urdf(model: BodyModel, *, damping: bool = False, rotors: dict | None = None) -> str:
    """Return the URDF XML of ``model`` (the body only; no floor).

    Joint damping is written as 0 unless ``damping``: PyBullet applies URDF joint
    damping explicitly, and with the light hands and dummy links the body then
    blows up at a 500 Hz step (measured for damping 0.5 and 2 N m s/rad), so the
    PyBullet body is undamped and trackers damp it through their PD gains.

    ``rotors`` (hinge name -> inertia, :func:`rotor_inertias`) adds rotors in place of the armature
    (see the module docstring).
    """
    inertials = model.inertials()
    rgba = fmt(model.rgba)
    out = ['<?xml version="1.0"?>', f'<robot name={quoteattr(model.name)}>',
           f'  <material name="skin"><color rgba="{rgba}"/></material>']

    def link_xml(name: str, mass: float, com, moments, axes, geoms) -> None:
        out.append(f"  <link name={quoteattr(name)}>")
        out.append(f'    <inertial><origin xyz="{fmt(com)}" rpy="{fmt(_rpy(axes))}"/><mass value="{fmt(mass)}"/>'
                   f'<inertia ixx="{fmt(moments[0])}" ixy="0" ixz="0" iyy="{fmt(moments[1])}" iyz="0" '
                   f'izz="{fmt(moments[2])}"/></inertial>')
        for g in geoms:
            origin, geom = _shape_xml(g)
            out.append(f"    <collision>{origin}<geometry>{geom}</geometry></collision>")
            out.append(f'    <visual>{origin}<geometry>{geom}</geometry><material name="skin"/></visual>')
        out.append("  </link>")

    def dummy_xml(name: str) -> None:
        d = fmt(DUMMY_INERTIA)
        out.append(f'  <link name={quoteattr(name)}><inertial><origin xyz="0 0 0" rpy="0 0 0"/>'
                   f'<mass value="{fmt(DUMMY_MASS)}"/><inertia ixx="{d}" ixy="0" ixz="0" iyy="{d}" iyz="0" '
                   f'izz="{d}"/></inertial></link>')

    rotors = rotors or {}

    for i in model.dfs_order():
        link = model.links[i]
        mass, com, moments, axes = inertials[i]
        # the dummy links' mass comes out of the link's own, so the totals match the MJCF exactly
        n_dummy = max(len(link.hinges) - 1, 0)
        scale = (mass - n_dummy * DUMMY_MASS) / mass
        # a rotor (the same about every axis) adds to the principal moments, and, massless, about the
        # centre of mass as about any point
        rotor = sum(rotors.get(h.name, 0.0) for h in link.hinges)
        link_xml(link.name, mass * scale, com, moments * scale + rotor, axes, link.geoms)
        if link.parent < 0:
            continue
        parent = model.links[link.parent].name
        chain = [f"{link.name}__{h.axis}" for h in link.hinges[:-1]] + [link.name]
        if not link.hinges:
            out.append(f'  <joint name={quoteattr(link.name + "__fixed")} type="fixed"><parent link={quoteattr(parent)}/>'
                       f'<child link={quoteattr(link.name)}/><origin xyz="{fmt(link.pos)}" rpy="0 0 0"/></joint>')
            continue
        prev = parent
        for k, (h, child) in enumerate(zip(link.hinges, chain)):
            if child != link.name:
                dummy_xml(child)
            xyz = fmt(link.pos) if k == 0 else "0 0 0"
            out.append(f'  <joint name={quoteattr(h.name)} type="revolute"><parent link={quoteattr(prev)}/>'
                       f'<child link={quoteattr(child)}/><origin xyz="{xyz}" rpy="0 0 0"/>'
                       f'<axis xyz="{_AXIS_VEC[h.axis]}"/>'
                       f'<limit lower="{fmt(h.range[0])}" upper="{fmt(h.range[1])}" effort="{fmt(h.torque)}" '
                       f'velocity="100"/><dynamics damping="{fmt(h.damping if damping else 0.0)}" friction="0"/></joint>')
            prev = child
    out.append("</robot>")
    return "\n".join(out) + "\n"


@dataclass(frozen=True)
class PyBulletLayout:
    """How a loaded PyBullet body maps onto the model's MuJoCo layout.

    Attributes:
        joint_indices: PyBullet joint index of each hinge, in MuJoCo qpos/actuator order.
        link_indices: PyBullet link index of each model link (model order; -1 = base).
        base_inertial_pos: the base's inertial-frame offset in the root link frame.
        base_inertial_orn: its orientation (x, y, z, w), PyBullet's convention.
        floor: body id of the floor plane, or -1.
    """

    joint_indices: tuple[int, ...]
    link_indices: tuple[int, ...]
    base_inertial_pos: tuple[float, float, float]
    base_inertial_orn: tuple[float, float, float, float]
    floor: int = -1


def load_into_pybullet(client: int, model: BodyModel, hinge_order: list[str], *, floor: bool = True,
                       configure_world: bool = True, self_collision: bool = True,
                       rotors: dict | None = None, soft_pairs_collide: bool = False) -> tuple[int, PyBulletLayout]:
    """Load ``model`` into PyBullet client ``client``; returns ``(body id, layout)``.

    The body starts in the rest pose at ``model.root_height``. Default velocity
    motors are switched off (force 0), so the joints are passive until the
    caller applies torques (``TORQUE_CONTROL``). With ``floor`` a static plane
    is added; with ``configure_world`` gravity is -9.81 and the time step is
    ``model.timestep``. Friction: PyBullet multiplies the two surfaces'
    coefficients, so floor and links each get ``sqrt(model.friction)``. ``rotors``: see
    :func:`build_urdf`. PyBullet cannot soften the contacts of one pair of links, so the
    model's ``soft_pairs`` do not collide at all unless ``soft_pairs_collide`` (then they are
    hard, like every other contact).
    """
    import pybullet as p

    text = build_urdf(model, rotors=rotors)
    fd, path = tempfile.mkstemp(prefix=f"{model.name}_", suffix=".urdf")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        flags = p.URDF_USE_INERTIA_FROM_FILE | (p.URDF_USE_SELF_COLLISION if self_collision else 0)
        body = p.loadURDF(path, basePosition=[0, 0, 0], useFixedBase=False, flags=flags,
                          physicsClientId=client)
    finally:
        os.unlink(path)
    if body < 0:
        raise RuntimeError("PyBullet failed to load the generated URDF")
    by_joint, by_link = {}, {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        by_joint[info[1].decode()] = j
        by_link[info[12].decode()] = j
    joint_indices = tuple(by_joint[n] for n in hinge_order)
    link_indices = tuple(-1 if l.parent < 0 else by_link[l.name] for l in model.links)
    dyn = p.getDynamicsInfo(body, -1, physicsClientId=client)
    layout = PyBulletLayout(joint_indices, link_indices, tuple(dyn[3]), tuple(dyn[4]))
    mu = float(np.sqrt(model.friction))
    for j in [-1] + list(range(p.getNumJoints(body, physicsClientId=client))):
        p.changeDynamics(body, j, lateralFriction=mu, linearDamping=0.0, angularDamping=0.0,
                         physicsClientId=client)
    p.setJointMotorControlArray(body, list(joint_indices), p.VELOCITY_CONTROL, forces=[0.0] * len(joint_indices),
                                physicsClientId=client)
    if self_collision:
        name_to_link = {l.name: li for l, li in zip(model.links, link_indices)}
        free = () if soft_pairs_collide else tuple(model.soft_pairs)
        for a, b in tuple(model.exclude) + free:
            p.setCollisionFilterPair(body, body, name_to_link[a], name_to_link[b], 0, physicsClientId=client)
    floor_id = setup_world(client, mu, model.timestep, floor=floor, configure_world=configure_world)
    layout = PyBulletLayout(layout.joint_indices, layout.link_indices, layout.base_inertial_pos,
                            layout.base_inertial_orn, floor_id)
    qpos = np.zeros(7 + len(joint_indices))
    qpos[2] = model.root_height
    qpos[3] = 1.0
    set_qpos(client, body, layout, qpos)
    return body, layout


def setup_world(client: int, mu: float, timestep: float | None, *, floor: bool, configure_world: bool) -> int:
    """Add a floor plane (friction ``mu``; -1 without one) and set gravity and the time step; returns the floor id."""
    import pybullet as p

    floor_id = -1
    if floor:
        shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
        floor_id = p.createMultiBody(0, shape, physicsClientId=client)
        p.changeDynamics(floor_id, -1, lateralFriction=mu, physicsClientId=client)
    if configure_world:
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        if timestep:
            p.setTimeStep(float(timestep), physicsClientId=client)
    return floor_id


def _xyzw(q_wxyz) -> list[float]:
    w, x, y, z = q_wxyz
    return [float(x), float(y), float(z), float(w)]


def set_qpos(client: int, body: int, layout: PyBulletLayout, qpos, qvel=None) -> None:
    """Put the PyBullet body in MuJoCo state ``qpos`` (nq,) and optionally ``qvel`` (nv,)."""
    import pybullet as p

    qpos = np.asarray(qpos, dtype=np.float64)
    quat = qpos[3:7] / np.linalg.norm(qpos[3:7])
    pos, orn = p.multiplyTransforms(qpos[:3].tolist(), _xyzw(quat), list(layout.base_inertial_pos),
                                    list(layout.base_inertial_orn))
    p.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=client)
    rates = np.zeros(len(layout.joint_indices)) if qvel is None else np.asarray(qvel, float)[6:]
    for j, q, qd in zip(layout.joint_indices, qpos[7:], rates):
        p.resetJointState(body, j, float(q), float(qd), physicsClientId=client)
    if qvel is None:
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=client)
    else:
        qvel = np.asarray(qvel, dtype=np.float64)
        rot = np.array(p.getMatrixFromQuaternion(_xyzw(quat))).reshape(3, 3)
        omega = rot @ qvel[3:6]
        v_com = qvel[:3] + np.cross(omega, rot @ np.asarray(layout.base_inertial_pos))
        p.resetBaseVelocity(body, v_com.tolist(), omega.tolist(), physicsClientId=client)


def get_state(client: int, body: int, layout: PyBulletLayout) -> tuple[np.ndarray, np.ndarray]:
    """Read the PyBullet body back as MuJoCo ``(qpos (nq,), qvel (nv,))``."""
    import pybullet as p

    com, orn = p.getBasePositionAndOrientation(body, physicsClientId=client)
    inv_pos, inv_orn = p.invertTransform(list(layout.base_inertial_pos), list(layout.base_inertial_orn))
    pos, q = p.multiplyTransforms(com, orn, inv_pos, inv_orn)
    quat = np.array([q[3], q[0], q[1], q[2]])
    if quat[0] < 0:
        quat = -quat
    v_com, omega = p.getBaseVelocity(body, physicsClientId=client)
    rot = np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)
    omega = np.asarray(omega)
    v_origin = np.asarray(v_com) - np.cross(omega, rot @ np.asarray(layout.base_inertial_pos))
    states = p.getJointStates(body, list(layout.joint_indices), physicsClientId=client)
    angles = np.array([s[0] for s in states])
    rates = np.array([s[1] for s in states])
    qpos = np.concatenate([pos, quat, angles])
    qvel = np.concatenate([v_origin, rot.T @ omega, rates])
    return qpos, qvel


def link_frames(client: int, body: int, layout: PyBulletLayout) -> tuple[np.ndarray, np.ndarray]:
    """World positions (L, 3) and rotation matrices (L, 3, 3) of the model links' frames (model order)."""
    import pybullet as p

    qpos, _ = get_state(client, body, layout)
    pos = np.zeros((len(layout.link_indices), 3))
    rot = np.zeros((len(layout.link_indices), 3, 3))
    child = [li for li in layout.link_indices if li >= 0]
    states = p.getLinkStates(body, child, computeForwardKinematics=True, physicsClientId=client)
    it = iter(states)
    for k, li in enumerate(layout.link_indices):
        if li < 0:
            pos[k] = qpos[:3]
            w, x, y, z = qpos[3:7]
            rot[k] = np.array(p.getMatrixFromQuaternion([x, y, z, w])).reshape(3, 3)
        else:
            s = next(it)
            pos[k] = s[4]
            rot[k] = np.array(p.getMatrixFromQuaternion(s[5])).reshape(3, 3)
    return pos, rot
