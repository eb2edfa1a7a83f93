"""Physical sanity measurements of an embodiment, shared by the contract checks and `physmodpo demo`.

* :func:`fk_error` — how far the simulator's body positions are from the project's FK;
* :func:`passive_drop` — drop the unactuated body from its rest pose and report how it comes to rest.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Literal

import numpy as np

__all__ = ["fk_error", "DropReport", "passive_drop", "body_ids", "lowest_point"]


def body_ids(embodiment, model) -> list[int]:
    """MuJoCo body id of each skeleton joint (through ``embodiment.body_of_joint`` when present)."""
    import mujoco

    mapping = getattr(embodiment, "body_of_joint", None) or {}
    ids = []
    for name in embodiment.skeleton.joint_names:
        body = mapping.get(name, name)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid < 0:
            raise AssertionError(f"skeleton joint {name!r} has no MuJoCo body {body!r}")
        ids.append(bid)
    return ids


def fk_error(embodiment, motions: Iterable, model=None) -> float:
    """Largest distance (m) between MuJoCo body positions and ``Motion.positions`` over all frames."""
    import mujoco

    model = model or mujoco.MjModel.from_xml_string(embodiment.mjcf())
    data = mujoco.MjData(model)
    ids = body_ids(embodiment, model)
    worst = 0.0
    for motion in motions:
        qpos = np.asarray(embodiment.motion_to_qpos(motion))
        pos = motion.positions
        for t in range(motion.n_frames):
            data.qpos[:] = qpos[t]
            mujoco.mj_kinematics(model, data)
            worst = max(worst, float(np.abs(data.xpos[ids] - pos[t]).max()))
    return worst


@dataclass(frozen=True)
class DropReport:
    """How an unactuated body came to rest."""

    simulator: str
    seconds: float
    finite: bool
    root_height: float  #: final root height, m
    max_speed: float  #: final largest body speed, m/s
    settle_time: float  #: first time after which every body stays under 0.5 m/s (inf if never)
    lowest: float  #: final signed distance of the lowest geom to the floor, m (negative = penetration)
    wall_seconds: float

    @property
    def at_rest(self) -> bool:
        return self.finite and self.max_speed < 0.5


def lowest_point(model, data) -> float:
    """Signed distance of the lowest body geom to the floor plane(s), m (negative = penetration)."""
    import mujoco

    floors = [g for g in range(model.ngeom)
              if model.geom_bodyid[g] == 0 and model.geom_type[g] == int(mujoco.mjtGeom.mjGEOM_PLANE)]
    if not floors:
        raise AssertionError("no floor plane")
    best = np.inf
    fromto = np.zeros(6)
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue
        for f in floors:
            best = min(best, mujoco.mj_geomDistance(model, data, g, f, 1.0, fromto))
    return float(best)


def _rest_qpos(embodiment, model) -> np.ndarray:
    if hasattr(embodiment, "rest_qpos"):
        return np.asarray(embodiment.rest_qpos(), dtype=np.float64)
    return np.array(model.qpos0)


def passive_drop(embodiment, simulator: Literal["mujoco", "pybullet"] = "mujoco", seconds: float = 3.0,
                 model=None) -> DropReport:
    """Simulate the rest pose with zero joint torque for ``seconds`` and report the final state."""
    import time

    t0 = time.perf_counter()
    if simulator == "mujoco":
        speeds, heights, finite, dt, low = _drop_mujoco(embodiment, seconds, model)
    elif simulator == "pybullet":
        speeds, heights, finite, dt, low = _drop_pybullet(embodiment, seconds)
    else:
        raise ValueError(f"unknown simulator {simulator!r}; use mujoco or pybullet")
    fast = np.nonzero(speeds >= 0.5)[0]
    settle = 0.0 if fast.size == 0 else (np.inf if fast[-1] == len(speeds) - 1 else (fast[-1] + 1) * dt)
    return DropReport(simulator, seconds, finite, float(heights[-1]), float(speeds[-1]), float(settle), float(low),
                      time.perf_counter() - t0)


def _drop_mujoco(embodiment, seconds, model):
    import mujoco

    model = model or mujoco.MjModel.from_xml_string(embodiment.mjcf())
    data = mujoco.MjData(model)
    data.qpos[:] = _rest_qpos(embodiment, model)
    data.ctrl[:] = 0.0
    steps = int(round(seconds / model.opt.timestep))
    every = max(1, int(round(0.02 / model.opt.timestep)))
    speeds, heights = [], []
    vel = np.zeros(6)
    for k in range(steps):
        mujoco.mj_step(model, data)
        if not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
            return np.array([np.inf]), np.array([np.nan]), False, model.opt.timestep * every, np.nan
        if (k + 1) % every == 0:
            s = 0.0
            for b in range(1, model.nbody):
                mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, b, vel, 0)
                s = max(s, float(np.linalg.norm(vel[3:])))
            speeds.append(s)
            heights.append(float(data.qpos[2]))
    return np.array(speeds), np.array(heights), True, model.opt.timestep * every, lowest_point(model, data)


def _drop_pybullet(embodiment, seconds):
    import pybullet as p

    client = p.connect(p.DIRECT)
    try:
        body = embodiment.load_pybullet(client)
        dt = float(p.getPhysicsEngineParameters(physicsClientId=client)["fixedTimeStep"])
        steps = int(round(seconds / dt))
        every = max(1, int(round(0.02 / dt)))
        links = list(range(p.getNumJoints(body, physicsClientId=client)))
        speeds, heights = [], []
        for k in range(steps):
            p.stepSimulation(physicsClientId=client)
            if (k + 1) % every == 0:
                pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=client)
                lin, _ = p.getBaseVelocity(body, physicsClientId=client)
                states = p.getLinkStates(body, links, computeLinkVelocity=1, physicsClientId=client)
                s = max([float(np.linalg.norm(lin))] + [float(np.linalg.norm(st[6])) for st in states])
                if not np.all(np.isfinite(pos)) or not np.isfinite(s):
                    return np.array([np.inf]), np.array([np.nan]), False, dt * every, np.nan
                speeds.append(s)
                heights.append(float(pos[2]))
        floor = embodiment.pybullet_floor(client, body) if hasattr(embodiment, "pybullet_floor") else -1
        low = np.nan
        if floor >= 0:
            pts = p.getClosestPoints(body, floor, 0.5, physicsClientId=client)
            low = min((pt[8] for pt in pts), default=np.inf)  # contact distance, negative = penetration
        return np.array(speeds), np.array(heights), True, dt * every, float(low)
    finally:
        p.disconnect(client)
