"""Convert a compiled ``mujoco.MjModel`` (free-floating base + hinge joints) to URDF, and load it into PyBullet.

PyBullet cannot load the menagerie MJCFs with everything kept (meshes,
explicit inertials, rotated body frames), so the robot is written from the
*compiled* model instead:

* one URDF link per MuJoCo body (the world excluded), named after it; the link
  frame is the MuJoCo body frame, so PyBullet link frames equal ``data.xpos`` /
  ``data.xmat`` for the same ``qpos``;
* the inertial block holds the body's mass, its centre of mass (``body_ipos``)
  and its principal inertia (``body_inertia``) in the principal frame
  (``body_iquat``), loaded with ``URDF_USE_INERTIA_FROM_FILE``;
* a body with one hinge becomes a ``revolute`` joint (``continuous`` when
  the hinge has no range) at ``body_pos`` / ``body_quat`` in its parent, about
  ``jnt_axis``, with the range and the actuator effort limit; a body with no
  joint is ``fixed``; a body with ``n > 1`` hinges becomes a chain of ``n``
  revolute joints with ``n - 1`` dummy links of :data:`DUMMY_MASS` (taken out
  of the body's mass, so totals agree) -- MuJoCo composes a body's joints in
  order, and so does the chain;
* collision geoms (``contype | conaffinity`` non-zero) become boxes, spheres,
  cylinders, capsules, or meshes: MuJoCo's compiled mesh vertices/faces (already
  in the geom frame) are written to ``.obj`` files in a temporary folder, which
  PyBullet reads as convex hulls -- MuJoCo collides meshes as convex hulls too.

Hinges must pass through their body origin (``jnt_pos == 0``), which holds for
the Unitree models. The loaded body uses the qpos layout helpers of
:mod:`._urdf_builder` (:class:`~._urdf_builder.PyBulletLayout`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from xml.sax.saxutils import quoteattr

import numpy as np

from physmodpo_core.rotations import matrix_to_euler, quat_to_matrix

from ._model import fmt

__all__ = ["mjmodel_to_urdf", "load_mjmodel_into_pybullet", "DUMMY_MASS", "collision_geoms"]

#: Mass (kg) and inertia (kg m^2) of each dummy link between stacked hinges.
DUMMY_MASS = 1e-3
DUMMY_INERTIA = 1e-6

# mjtGeom / mjtJoint codes (stable across MuJoCo 2.x-3.x)
_PLANE, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = 0, 2, 3, 4, 5, 6, 7
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3


def _rpy_of_quat(q) -> str:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a (w, x, y, z) quaternion."""
    yaw, pitch, roll = matrix_to_euler(quat_to_matrix(np.asarray(q, dtype=np.float64)), "zyx")
    return fmt([roll, pitch, yaw])


def collision_geoms(model, body: int) -> list[int]:
    """Ids of the geoms of ``body`` that take part in collisions."""
    return [g for g in range(model.ngeom)
            if model.geom_bodyid[g] == body and (model.geom_contype[g] or model.geom_conaffinity[g])]


def _write_obj(model, mesh_id: int, path: str) -> None:
    va, vn = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    fa, fn = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
    verts = model.mesh_vert[va:va + vn]
    faces = model.mesh_face[fa:fa + fn] + 1
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"f {a} {b} {c}" for a, b, c in faces]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def _geom_xml(model, g: int, mesh_dir: str | None) -> str | None:
    """The ``<collision>`` element of geom ``g`` (None for unsupported shapes)."""
    t = int(model.geom_type[g])
    size = model.geom_size[g]
    origin = f'<origin xyz="{fmt(model.geom_pos[g])}" rpy="{_rpy_of_quat(model.geom_quat[g])}"/>'
    if t == _SPHERE:
        shape = f'<sphere radius="{fmt(size[0])}"/>'
    elif t == _CAPSULE:
        shape = f'<capsule radius="{fmt(size[0])}" length="{fmt(2 * size[1])}"/>'
    elif t == _CYLINDER:
        shape = f'<cylinder radius="{fmt(size[0])}" length="{fmt(2 * size[1])}"/>'
    elif t == _BOX:
        shape = f'<box size="{fmt(2 * size)}"/>'
    elif t == _ELLIPSOID:  # approximated by the sphere of the mean radius
        shape = f'<sphere radius="{fmt(float(np.mean(size)))}"/>'
    elif t == _MESH:
        if mesh_dir is None:
            return None
        mid = int(model.geom_dataid[g])
        path = os.path.join(mesh_dir, f"mesh_{mid}.obj")
        if not os.path.exists(path):
            _write_obj(model, mid, path)
        shape = f'<mesh filename={quoteattr(path)} scale="1 1 1"/>'
    else:
        return None
    return f"<collision>{origin}<geometry>{shape}</geometry></collision>"


def mjmodel_to_urdf(model, *, torque_limits: dict[str, float] | None = None, mesh_dir: str | None = None,
                    name: str | None = None) -> str:
    """Return the URDF XML of a compiled MuJoCo model (body tree below the world; the floor is not written).

    Args:
        model: a compiled ``mujoco.MjModel`` whose first body carries a free joint.
        torque_limits: hinge joint name -> effort limit (N m); 0 where absent.
        mesh_dir: folder for the ``.obj`` files of mesh geoms; ``None`` leaves mesh geoms out.
        name: the robot name (default: the model's).
    """
    import mujoco

    torque_limits = torque_limits or {}
    jname = lambda j: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint_{j}"  # noqa: E731
    bname = lambda b: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}"  # noqa: E731
    robot = name or (model.names[:model.names.find(b"\0")].decode() if model.names else "robot") or "robot"
    out = ['<?xml version="1.0"?>', f"<robot name={quoteattr(robot)}>"]
    d = fmt(DUMMY_INERTIA)
    for b in range(1, model.nbody):
        joints = list(range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]))
        hinges = [j for j in joints if model.jnt_type[j] == _HINGE]
        if b == 1:
            if not joints or model.jnt_type[joints[0]] != _FREE:
                raise ValueError("the first body must carry a free joint")
        elif len(hinges) != len(joints):
            raise ValueError(f"body {bname(b)!r}: only hinge joints are supported below the root")
        for j in hinges:
            if np.abs(model.jnt_pos[j]).max() > 1e-9:
                raise ValueError(f"joint {jname(j)!r}: hinges off the body origin are not supported")
        n_dummy = max(len(hinges) - 1, 0)
        mass = float(model.body_mass[b])
        scale = (mass - n_dummy * DUMMY_MASS) / mass if mass > 0 else 1.0
        inertia = model.body_inertia[b] * scale
        out.append(f"  <link name={quoteattr(bname(b))}>")
        out.append(f'    <inertial><origin xyz="{fmt(model.body_ipos[b])}" rpy="{_rpy_of_quat(model.body_iquat[b])}"/>'
                   f'<mass value="{fmt(mass * scale)}"/><inertia ixx="{fmt(inertia[0])}" ixy="0" ixz="0" '
                   f'iyy="{fmt(inertia[1])}" iyz="0" izz="{fmt(inertia[2])}"/></inertial>')
        for g in collision_geoms(model, b):
            if model.geom_type[g] == _PLANE:
                continue
            xml = _geom_xml(model, g, mesh_dir)
            if xml:
                out.append("    " + xml)
        out.append("  </link>")
        if b == 1:
            continue
        parent = bname(int(model.body_parentid[b]))
        origin = f'<origin xyz="{fmt(model.body_pos[b])}" rpy="{_rpy_of_quat(model.body_quat[b])}"/>'
        if not hinges:
            out.append(f"  <joint name={quoteattr(bname(b) + '__fixed')} type=\"fixed\"><parent link={quoteattr(parent)}/>"
                       f"<child link={quoteattr(bname(b))}/>{origin}</joint>")
            continue
        prev = parent
        for k, j in enumerate(hinges):
            child = bname(b) if k == len(hinges) - 1 else f"{bname(b)}__{k}"
            if child != bname(b):
                out.append(f'  <link name={quoteattr(child)}><inertial><origin xyz="0 0 0" rpy="0 0 0"/>'
                           f'<mass value="{fmt(DUMMY_MASS)}"/><inertia ixx="{d}" ixy="0" ixz="0" iyy="{d}" iyz="0" '
                           f'izz="{d}"/></inertial></link>')
            jo = origin if k == 0 else '<origin xyz="0 0 0" rpy="0 0 0"/>'
            effort = float(torque_limits.get(jname(j), 0.0))
            if model.jnt_limited[j]:
                lo, hi = model.jnt_range[j]
                kind = "revolute"
                limit = f'<limit lower="{fmt(lo)}" upper="{fmt(hi)}" effort="{fmt(effort)}" velocity="100"/>'
            else:
                kind = "continuous"
                limit = f'<limit effort="{fmt(effort)}" velocity="100"/>'
            out.append(f"  <joint name={quoteattr(jname(j))} type=\"{kind}\"><parent link={quoteattr(prev)}/>"
                       f"<child link={quoteattr(child)}/>{jo}<axis xyz=\"{fmt(model.jnt_axis[j])}\"/>{limit}"
                       f'<dynamics damping="0" friction="0"/></joint>')
            prev = child
    out.append("</robot>")
    return "\n".join(out) + "\n"


def load_mjmodel_into_pybullet(client: int, model, hinge_names: list[str], *, torque_limits=None,
                               friction: float = 1.0, timestep: float | None = None, floor: bool = True,
                               configure_world: bool = True, self_collision: bool = True,
                               exclude_pairs=(), initial_qpos=None):
    """Load the URDF of ``model`` into PyBullet client ``client``; returns ``(body id, PyBulletLayout)``.

    Default velocity motors are switched off (joints passive until torques are
    applied with ``TORQUE_CONTROL``); ``friction`` is split as ``sqrt`` between
    the links and the floor (PyBullet multiplies the two coefficients);
    ``exclude_pairs`` are body-name pairs whose self-collision is filtered out
    (parent-child pairs always are). ``initial_qpos`` (MuJoCo layout) is applied.
    """
    import pybullet as p

    from ._urdf_builder import PyBulletLayout, set_qpos, setup_world

    tmp = tempfile.mkdtemp(prefix="physmodpo_urdf_")
    try:
        path = os.path.join(tmp, "robot.urdf")
        with open(path, "w") as f:
            f.write(mjmodel_to_urdf(model, torque_limits=torque_limits, mesh_dir=tmp))
        flags = p.URDF_USE_INERTIA_FROM_FILE | (p.URDF_USE_SELF_COLLISION if self_collision else 0)
        body = p.loadURDF(path, basePosition=[0, 0, 0], useFixedBase=False, flags=flags, physicsClientId=client)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if body < 0:
        raise RuntimeError("PyBullet failed to load the converted URDF")
    import mujoco

    by_joint, by_link = {}, {}
    n_joints = p.getNumJoints(body, physicsClientId=client)
    for j in range(n_joints):
        info = p.getJointInfo(body, j, physicsClientId=client)
        by_joint[info[1].decode()] = j
        by_link[info[12].decode()] = j
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    joint_indices = tuple(by_joint[n] for n in hinge_names)
    link_indices = tuple(-1 if k == 0 else by_link[n] for k, n in enumerate(bodies))
    dyn = p.getDynamicsInfo(body, -1, physicsClientId=client)
    mu = float(np.sqrt(friction))
    for j in [-1] + list(range(n_joints)):
        p.changeDynamics(body, j, lateralFriction=mu, linearDamping=0.0, angularDamping=0.0,
                         jointDamping=0.0, physicsClientId=client)
    p.setJointMotorControlArray(body, list(joint_indices), p.VELOCITY_CONTROL, forces=[0.0] * len(joint_indices),
                                physicsClientId=client)
    if self_collision:
        name_to_link = dict(zip(bodies, link_indices))
        for a, b in exclude_pairs:
            p.setCollisionFilterPair(body, body, name_to_link[a], name_to_link[b], 0, physicsClientId=client)
    floor_id = setup_world(client, mu, timestep, floor=floor, configure_world=configure_world)
    layout = PyBulletLayout(joint_indices, link_indices, tuple(dyn[3]), tuple(dyn[4]), floor_id)
    if initial_qpos is not None:
        set_qpos(client, body, layout, initial_qpos)
    return body, layout
