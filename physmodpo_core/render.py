"""Offscreen rendering of motions on an embodiment's MuJoCo model (``MUJOCO_GL=egl``).

Several motions can be shown side by side (each in its own copy of the body,
spaced along the world Y axis) so that a reference and its tracked version can
be compared; the camera follows their mean pelvis position.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = ["render_motions", "side_by_side_mjcf"]

_COLORS = ["0.85 0.55 0.35 1", "0.35 0.6 0.85 1", "0.45 0.8 0.45 1", "0.8 0.4 0.7 1"]
_OVERLAY_REFERENCE = "0.8 0.8 0.8 0.35"


def side_by_side_mjcf(mjcf: str, n: int, colors: Sequence[str] | None = None) -> str:
    """An MJCF with ``n`` copies of the body of ``mjcf`` (prefixed ``c0_``, ``c1_`` ...), no actuators.

    Copies are tinted differently (``colors``: one ``"r g b a"`` per copy, default a fixed
    palette) and do not collide with each other. Default classes stay (a robot's geoms take their
    sizes from them); a light or camera that targets a body of the model targets that body in the
    first copy (in its own copy where it is inside one).
    """
    palette = list(colors) if colors else _COLORS
    import xml.etree.ElementTree as ET

    root = ET.fromstring(mjcf)
    world = root.find("worldbody")
    bodies = [b for b in world.findall("body")]
    for tag in ("actuator", "contact", "sensor", "equality", "tendon", "keyframe"):
        for el in root.findall(tag):
            root.remove(el)
    for b in bodies:
        world.remove(b)
    for el in world.iter():  # what stays in the world (lights, cameras) looks at the first copy
        if el.tag in ("light", "camera") and "target" in el.attrib:
            el.attrib["target"] = f"c0_{el.attrib['target']}"
    for i in range(n):
        for b in bodies:
            copy = ET.fromstring(ET.tostring(b))
            for el in copy.iter():
                if "name" in el.attrib:
                    el.attrib["name"] = f"c{i}_{el.attrib['name']}"
                if el.tag in ("light", "camera") and "target" in el.attrib:
                    el.attrib["target"] = f"c{i}_{el.attrib['target']}"
                if el.tag == "geom":
                    el.attrib["rgba"] = palette[i % len(palette)]
                    el.attrib["contype"] = "0"
                    el.attrib["conaffinity"] = "0"
                    el.attrib.pop("material", None)  # (a material's colour would hide the tint)
            world.append(copy)
    return ET.tostring(root, encoding="unicode")


def render_motions(embodiment, motions: Sequence, path: str | Path, *, width: int = 480, height: int = 360,
                   spacing: float = 1.2, fps: float | None = None, layout: str = "side") -> Path:
    """Render ``motions`` (on ``embodiment.skeleton``) side by side to ``path`` (.gif or .mp4).

    ``layout="overlay"`` puts every body at its own place in the world instead (no spacing):
    the first motion (the reference) is drawn translucent grey, the others tinted opaque,
    so a tracked motion can be seen against its reference. The file is written atomically.
    Returns the path.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    import imageio.v2 as imageio
    import mujoco

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: video must end in .gif or .mp4")
    if not motions:
        raise ValueError("no motions to render")
    if layout not in ("side", "overlay"):
        raise ValueError(f"layout must be 'side' or 'overlay', got {layout!r}")
    n = len(motions)
    colors = None
    if layout == "overlay":
        spacing = 0.0
        colors = [_OVERLAY_REFERENCE] + _COLORS[1:] + _COLORS[:1]
    model = mujoco.MjModel.from_xml_string(side_by_side_mjcf(embodiment.mjcf(), n, colors))
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data = mujoco.MjData(model)
    qposes = [embodiment.motion_to_qpos(m) for m in motions]
    nq = qposes[0].shape[1]
    shift = (np.arange(n) - (n - 1) / 2.0) * spacing
    n_frames = max(q.shape[0] for q in qposes)
    fps = float(fps or motions[0].fps)
    renderer = mujoco.Renderer(model, height, width)
    cam = mujoco.MjvCamera()
    # a three-quarter view: side-by-side copies (spaced along y) do not hide each other
    cam.distance, cam.elevation, cam.azimuth = 3.2 + 0.6 * n, -18.0, 125.0
    frames = []
    try:
        for t in range(n_frames):
            for i, q in enumerate(qposes):
                row = q[min(t, q.shape[0] - 1)].copy()
                row[1] += shift[i]
                data.qpos[i * nq:(i + 1) * nq] = row
            mujoco.mj_kinematics(model, data)
            cam.lookat[:] = [np.mean([q[min(t, q.shape[0] - 1), 0] for q in qposes]), 0.0, 0.9]
            renderer.update_scene(data, camera=cam)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    tmp = Path(tempfile.mkstemp(prefix=".render-", suffix=suffix, dir=path.parent if path.parent.exists() else None)[1])
    try:
        if suffix == ".gif":
            imageio.mimsave(tmp, frames[::2], duration=2.0 / fps, loop=0)
        else:
            imageio.mimsave(tmp, frames, fps=fps, codec="libx264", quality=7, macro_block_size=8)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path

