"""A simulator-neutral description of an articulated body, with exact inertias.

The SMPL embodiment (and any later hand-built body) is described once as a
:class:`BodyModel`: a tree of rigid :class:`Link` s, each holding primitive
:class:`Geom` s and up to three :class:`Hinge` s, and written out to MJCF
(:mod:`._mjcf_builder`) and URDF (:mod:`._urdf_builder`) from the same
numbers. Inertias are computed here analytically (exact capsules, boxes,
spheres) and written explicitly to both files, so MuJoCo and PyBullet get the
same mass, centre of mass and principal inertia for every link.

Also here: the intrinsic Euler decomposition used to turn a joint's local
rotation into its hinge angles, for any order of three distinct axes.

Only numpy is imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from physmodpo_core.rotations import quat_to_matrix

__all__ = ["Geom", "Hinge", "Link", "BodyModel", "geom_mass_inertia", "link_inertial",
           "fmt"]



def fmt(x) -> str:
    """Deterministic, compact float formatting for XML (9 significant digits, no ``-0``)."""
    vals = np.atleast_1d(np.asarray(x, dtype=np.float64)).ravel()
    out = []
    for v in vals:
        s = f"{v:.9g}"
        if s in ("-0", "-0.0"):
            s = "0"
        out.append(s)
    return " ".join(out)


# ----------------------------------------------------------------------------- description


@dataclass(frozen=True)
class Geom:
    """A primitive collision/visual shape, in its link's frame.

    kind: ``"capsule"`` (``p0``, ``p1`` segment ends and ``size = (radius,)``),
    ``"sphere"`` (``pos``, ``size = (radius,)``) or ``"box"`` (``pos``, ``quat``
    (w, x, y, z) and ``size`` = half extents).
    """

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    p0: tuple[float, float, float] | None = None
    p1: tuple[float, float, float] | None = None
    name: str = ""


@dataclass(frozen=True)
class Hinge:
    """One rotational degree of freedom about a unit axis of the link frame (through its origin)."""

    name: str
    axis: str  # "x", "y" or "z"
    range: tuple[float, float]  # radians
    torque: float  # Nm, actuator limit
    damping: float
    armature: float


@dataclass(frozen=True)
class Link:
    """A rigid body: its frame sits at ``pos`` in its parent's frame (no rotation)."""

    name: str
    parent: int  # index into BodyModel.links, -1 for the root
    pos: tuple[float, float, float]
    geoms: tuple[Geom, ...]
    hinges: tuple[Hinge, ...] = ()


@dataclass(frozen=True)
class BodyModel:
    """A tree of links (root first, parents before children) plus world settings."""

    name: str
    links: tuple[Link, ...]
    density: float
    friction: float
    timestep: float
    root_height: float
    exclude: tuple[tuple[str, str], ...] = ()
    #: body pairs whose contacts yield like flesh (MuJoCo ``<pair>`` with ``soft_solimp`` in place
    #: of the default contact; PyBullet, which cannot soften a pair, lets them pass through each other
    #: unless told to keep them hard, see ``_urdf_builder.load_into_pybullet``)
    soft_pairs: tuple[tuple[str, str], ...] = ()
    soft_solimp: tuple[float, ...] = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default
    rgba: tuple[float, float, float, float] = (0.8, 0.6, 0.5, 1.0)
    extra: dict = field(default_factory=dict)

    def children(self, i: int) -> list[int]:
        return [c for c, l in enumerate(self.links) if l.parent == i]

    def dfs_order(self) -> list[int]:
        """Link indices in depth-first pre-order (the order MuJoCo numbers bodies in)."""
        out: list[int] = []

        def visit(i: int) -> None:
            out.append(i)
            for c in self.children(i):
                visit(c)

        visit(0)
        return out

    def inertials(self) -> list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]:
        """Per link ``(mass, com (3,), principal inertia (3,), principal axes (3, 3) columns)``."""
        return [link_inertial(l.geoms, self.density) for l in self.links]


# ----------------------------------------------------------------------------- inertia


def _frame_z_to(d: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``d`` (deterministic)."""
    d = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, d)
    x /= np.linalg.norm(x)
    y = np.cross(d, x)
    return np.stack([x, y, d], axis=1)


def geom_mass_inertia(g: Geom, density: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, centre (3,) and inertia tensor about that centre (3, 3), in the link frame.

    The capsule is exact: a cylinder plus two hemispherical caps (each cap's
    centre of mass 3r/8 from its flat face).
    """
    if g.kind == "sphere":
        r = g.size[0]
        m = density * 4.0 / 3.0 * np.pi * r ** 3
        return m, np.asarray(g.pos, float), np.eye(3) * 0.4 * m * r * r
    if g.kind == "box":
        hx, hy, hz = g.size
        m = density * 8.0 * hx * hy * hz
        local = np.diag([hy * hy + hz * hz, hx * hx + hz * hz, hx * hx + hy * hy]) * m / 3.0
        rot = quat_to_matrix(g.quat)
        return m, np.asarray(g.pos, float), rot @ local @ rot.T
    if g.kind == "capsule":
        p0, p1 = np.asarray(g.p0, float), np.asarray(g.p1, float)
        r = g.size[0]
        d = p1 - p0
        h = 0.5 * np.linalg.norm(d)
        mc = density * np.pi * r * r * 2.0 * h
        ms = density * 4.0 / 3.0 * np.pi * r ** 3
        i_axial = 0.5 * mc * r * r + 0.4 * ms * r * r
        i_perp = mc * (r * r / 4.0 + h * h / 3.0) + ms * (0.4 * r * r + h * h + 0.75 * h * r)
        rot = _frame_z_to(d) if h > 0 else np.eye(3)
        local = np.diag([i_perp, i_perp, i_axial])
        return mc + ms, 0.5 * (p0 + p1), rot @ local @ rot.T
    raise ValueError(f"unknown geom kind {g.kind!r}")


def link_inertial(geoms, density: float) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Combine geoms into ``(mass, com, principal moments (3,), principal axes (3, 3))``.

    Overlapping geoms are counted twice (as MuJoCo's ``inertiafromgeom`` does).
    The axes form a proper rotation (det +1), columns in ascending moment order.
    """
    parts = [geom_mass_inertia(g, density) for g in geoms]
    mass = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, i in parts:
        r = c - com
        inertia += i + m * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    inertia = 0.5 * (inertia + inertia.T)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return float(mass), com, moments, axes
