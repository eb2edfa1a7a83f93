"""Gymnasium environments of physmodpo.

Importing this package registers nothing: call :func:`register_envs` once, then
``gymnasium.make("physmodpo/Tracking-smpl-mujoco-v0")``. The ids are
``physmodpo/Tracking-<embodiment>-<simulator>-v0`` for every embodiment the plugin
registry knows and both simulators (``mujoco``, ``pybullet``); keyword arguments to
``gymnasium.make`` go to :class:`~physmodpo_core.envs.tracking_env.TrackingEnv`.
"""

from __future__ import annotations

__all__ = ["register_envs", "env_id", "ENTRY_POINT"]

ENTRY_POINT = "physmodpo_core.envs.tracking_env:TrackingEnv"
_SIMULATORS = ("mujoco", "pybullet")


def env_id(embodiment: str, simulator: str) -> str:
    return f"physmodpo/Tracking-{embodiment}-{simulator}-v0"


def register_envs(registry=None) -> list[str]:
    """Register the tracking env ids (idempotent); returns every id, registered now or before.

    ``registry`` is a :class:`~physmodpo_core.registry.Registry` (default: the process-wide one)
    whose embodiments get ids; building an env is what imports the simulators.
    """
    import gymnasium

    from physmodpo_core.registry import get_registry

    registry = registry or get_registry()
    ids = []
    for name in registry.names("embodiment"):
        for sim in _SIMULATORS:
            eid = env_id(name, sim)
            if eid not in gymnasium.registry:
                gymnasium.register(id=eid, entry_point=ENTRY_POINT,
                                   kwargs={"embodiment": name, "simulator": sim})
            ids.append(eid)
    return ids
