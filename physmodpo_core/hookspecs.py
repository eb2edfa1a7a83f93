"""Hook specifications: one registration hook per plugin kind.

A plugin module (found through the ``physmodpo`` entry-point group, or
registered inline) implements any of these hooks and calls ``register`` once
per plugin it provides::

    from physmodpo_core import hookimpl

    @hookimpl
    def physmodpo_register_rewards(register):
        register("my-reward", factory="my_pkg.reward:MyReward", params=MyParams,
                 summary="what it scores")

``factory`` is either a callable ``factory(params) -> plugin`` or a lazy
``"module:attribute"`` string, imported only when the plugin is built, so
discovery itself imports nothing heavy. ``params`` is a dataclass whose fields
(with defaults) are the plugin's declared params; specs are validated against it.
"""

from __future__ import annotations

import pluggy

PROJECT = "physmodpo"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def physmodpo_register_embodiments(register) -> None:
    """Register embodiments (simulated bodies). See :class:`physmodpo_core.interfaces.Embodiment`."""


@hookspec
def physmodpo_register_generators(register) -> None:
    """Register motion generators. See :class:`physmodpo_core.interfaces.Generator`."""


@hookspec
def physmodpo_register_trackers(register) -> None:
    """Register trackers (the physics operator). See :class:`physmodpo_core.interfaces.Tracker`."""


@hookspec
def physmodpo_register_rewards(register) -> None:
    """Register rewards scored on tracked motions. See :class:`physmodpo_core.interfaces.Reward`."""


@hookspec
def physmodpo_register_selectors(register) -> None:
    """Register preference-pair selectors. See :class:`physmodpo_core.interfaces.PairSelector`."""


#: kind -> hook name
HOOKS = {
    "embodiment": "physmodpo_register_embodiments",
    "generator": "physmodpo_register_generators",
    "tracker": "physmodpo_register_trackers",
    "reward": "physmodpo_register_rewards",
    "selector": "physmodpo_register_selectors",
}
