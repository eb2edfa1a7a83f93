"""Contract checks: one list of small named checks per plugin kind.

A check is a function ``check_xxx(plugin, info)`` that raises ``AssertionError``
(or any exception) when the plugin breaks its contract. ``plugin`` is an
instance built with default params, ``info`` its :class:`PluginInfo`.

pytest runs every check over every registered plugin with ids like
``embodiment[smpl]-check_fk_matches_sim`` (see :func:`parametrize_plugins`);
``physmodpo plugins check NAME`` runs them from the command line
(:func:`run_checks`).
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass
from typing import Callable

from ..registry import PluginInfo, Registry, get_registry

__all__ = ["check", "checks_for", "CheckOutcome", "run_checks", "parametrize_plugins", "build_plugin"]

_CHECKS: dict[str, list[Callable]] = {}


def check(kind: str):
    """Decorator adding a check function to the list of ``kind``."""

    def deco(fn: Callable) -> Callable:
        if not fn.__name__.startswith("check_"):
            raise ValueError(f"check {fn.__name__} must be named check_*")
        _CHECKS.setdefault(kind, []).append(fn)
        return fn

    return deco


def _import_check_modules() -> None:
    from . import (common_checks, embodiment_checks, generator_checks, reward_checks,  # noqa: F401
                   selector_checks, tracker_checks)


def checks_for(kind: str) -> list[Callable]:
    _import_check_modules()
    return list(_CHECKS.get(kind, []))


_BUILT: dict[tuple[str, str, int], object] = {}


def build_plugin(info: PluginInfo, registry: Registry | None = None):
    """Build (once per process) the plugin with default params."""
    registry = registry or get_registry()
    key = (info.kind, info.name, id(registry))
    if key not in _BUILT:
        _BUILT[key] = registry.create(info.kind, info.name, {})
    return _BUILT[key]


@dataclass(frozen=True)
class CheckOutcome:
    kind: str
    plugin: str
    check: str
    passed: bool
    seconds: float
    message: str = ""

    @property
    def id(self) -> str:
        return f"{self.kind}[{self.plugin}]-{self.check}"


def run_checks(info: PluginInfo, registry: Registry | None = None) -> list[CheckOutcome]:
    """Run every check of the plugin's kind; never raises for a failing check."""
    out = []
    try:
        plugin = build_plugin(info, registry)
    except Exception as e:
        return [CheckOutcome(info.kind, info.name, "check_builds_with_defaults", False, 0.0, f"{type(e).__name__}: {e}")]
    for fn in checks_for(info.kind):
        t0 = time.perf_counter()
        try:
            fn(plugin, info)
            out.append(CheckOutcome(info.kind, info.name, fn.__name__, True, time.perf_counter() - t0))
        except Exception as e:
            msg = f"{type(e).__name__}: {e}" if str(e) else traceback.format_exc(limit=2).strip().splitlines()[-1]
            out.append(CheckOutcome(info.kind, info.name, fn.__name__, False, time.perf_counter() - t0, msg))
    return out


def parametrize_plugins(registry: Registry | None = None):
    """``(argnames, argvalues, ids)`` for ``pytest.mark.parametrize`` over every plugin and check."""
    registry = registry or get_registry()
    values, ids = [], []
    for info in registry.all():
        for fn in checks_for(info.kind):
            values.append((info, fn))
            ids.append(f"{info.kind}[{info.name}]-{fn.__name__}")
    return "info,check_fn", values, ids
