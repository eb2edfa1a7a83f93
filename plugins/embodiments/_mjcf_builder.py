"""Write a :class:`~._model.BodyModel` as MuJoCo MJCF (a string; no mujoco import needed).

Layout of the generated model:

* a floor plane ``floor`` (geom friction = ``model.friction``);
* the root link as a body with a free joint ``root`` starting at
  ``(0, 0, model.root_height)``;
* every other link as a nested body at its offset, carrying its hinges in the
  listed order (MuJoCo composes them left to right:
  ``R = R(h0) @ R(h1) @ R(h2)``), each with range, damping and armature;
* explicit ``<inertial>`` per body (principal frame), so the inertia does not
  depend on MuJoCo's geom-based computation;
* one ``<motor>`` per hinge, gear 1, ``ctrlrange = +-torque`` (ctrl is Nm);
* ``<contact><exclude>`` for the listed body pairs;
* for each soft body pair, an ``<exclude>`` of the default contact plus one ``<pair>`` per
  pair of their geoms (named ``<link>_geom<k>``) with the model's ``soft_solimp``.

The output is a pure function of the model: the same model gives the same bytes.
"""

from __future__ import annotations

from dataclasses import replace
from xml.sax.saxutils import quoteattr

import numpy as np

from physmodpo_core.rotations import matrix_to_quat

from ._model import BodyModel, fmt

__all__ = ["build_mjcf"]

_AXIS_VEC = {"x": "1 0 0", "y": "0 1 0", "z": "0 0 1"}


def _geom_xml(g, rgba: str, friction: float) -> str:
    common = f'rgba="{rgba}" friction="{fmt(friction)} 0.005 0.0001"'
    name = f" name={quoteattr(g.name)}" if g.name else ""
    if g.kind == "capsule":
        return (f'<geom{name} type="capsule" fromto="{fmt(np.r_[g.p0, g.p1])}" size="{fmt(g.size[0])}" '
                f'{common}/>')
    if g.kind == "sphere":
        return f'<geom{name} type="sphere" pos="{fmt(g.pos)}" size="{fmt(g.size[0])}" {common}/>'
    if g.kind == "box":
        return (f'<geom{name} type="box" pos="{fmt(g.pos)}" quat="{fmt(g.quat)}" size="{fmt(g.size)}" '
                f'{common}/>')
    raise ValueError(f"unknown geom kind {g.kind!r}")


def _geom_name(link: str, k: int, g) -> str:
    """The MJCF name of geom ``k`` of ``link``: its own, else ``<link>_geom<k>``."""
    return g.name or f"{link}_geom{k}"


def build_mjcf(model: BodyModel) -> str:
    """Return the MJCF XML of ``model`` standing on a floor plane."""
    inertials = model.inertials()
    rgba = fmt(model.rgba)
    soft = {n for pair in model.soft_pairs for n in pair}
    lines: list[str] = [
        f'<mujoco model={quoteattr(model.name)}>',
        '  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
        f'  <option timestep="{fmt(model.timestep)}" gravity="0 0 -9.81" integrator="implicitfast"/>',
        '  <default>',
        '    <joint type="hinge" limited="true"/>',
        '    <geom condim="3" contype="1" conaffinity="1"/>',
        '    <motor ctrllimited="true"/>',
        '  </default>',
        '  <visual><headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/></visual>',
        '  <worldbody>',
        '    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>',
        f'    <geom name="floor" type="plane" size="0 0 0.05" rgba="0.75 0.75 0.75 1" '
        f'friction="{fmt(model.friction)} 0.005 0.0001"/>',
    ]

    def emit(i: int, depth: int) -> None:
        link = model.links[i]
        pad = "  " * depth
        pos = (0.0, 0.0, model.root_height) if link.parent < 0 else link.pos
        lines.append(f'{pad}<body name={quoteattr(link.name)} pos="{fmt(pos)}">')
        if link.parent < 0:
            lines.append(f'{pad}  <freejoint name="root"/>')
        for h in link.hinges:
            lines.append(f'{pad}  <joint name={quoteattr(h.name)} axis="{_AXIS_VEC[h.axis]}" '
                         f'range="{fmt(h.range)}" damping="{fmt(h.damping)}" armature="{fmt(h.armature)}"/>')
        mass, com, moments, axes = inertials[i]
        quat = matrix_to_quat(axes)
        if quat[0] < 0:
            quat = -quat
        lines.append(f'{pad}  <inertial pos="{fmt(com)}" quat="{fmt(quat)}" mass="{fmt(mass)}" '
                     f'diaginertia="{fmt(moments)}"/>')
        for k, g in enumerate(link.geoms):
            if link.name in soft:
                g = replace(g, name=_geom_name(link.name, k, g))
            lines.append(f"{pad}  " + _geom_xml(g, rgba, model.friction))
        for c in model.children(i):
            emit(c, depth + 1)
        lines.append(f"{pad}</body>")

    emit(0, 2)
    lines.append("  </worldbody>")
    if model.exclude or model.soft_pairs:
        lines.append("  <contact>")
        for a, b in tuple(model.exclude) + tuple(model.soft_pairs):
            lines.append(f"    <exclude body1={quoteattr(a)} body2={quoteattr(b)}/>")
        links = {l.name: l for l in model.links}
        soft_attrs = (f'solimp="{fmt(model.soft_solimp)}" '
                      f'friction="{fmt(model.friction)} {fmt(model.friction)} 0.005 0.0001 0.0001"')
        for a, b in model.soft_pairs:
            for i, ga in enumerate(links[a].geoms):
                for j, gb in enumerate(links[b].geoms):
                    na, nb = _geom_name(a, i, ga), _geom_name(b, j, gb)
                    lines.append(f"    <pair geom1={quoteattr(na)} geom2={quoteattr(nb)} condim=\"3\" {soft_attrs}/>")
        lines.append("  </contact>")
    lines.append("  <actuator>")
    for i in model.dfs_order():
        for h in model.links[i].hinges:
            lines.append(f'    <motor name={quoteattr(h.name)} joint={quoteattr(h.name)} gear="1" '
                         f'ctrlrange="{fmt((-h.torque, h.torque))}"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"
