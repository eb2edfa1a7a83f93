"""Plugin discovery and construction.

Start-up order (explicit, run once by :meth:`Registry.load`):

1. the hook specs are added to a pluggy ``PluginManager``;
2. every module named in the ``physmodpo`` entry-point group of every
   installed distribution is imported and registered (the built-in plugins
   come in this way too);
3. ``check_pending()`` rejects hook implementations that match no spec;
4. each registration hook is called with a ``register`` callback; a key used
   twice within a kind is an error naming both distributions.

Nothing is discovered at import time. :func:`get_registry` returns the
process-wide registry, loaded on first use; tests build their own
:class:`Registry` or use :meth:`Registry.plugin_scope` to add a plugin inline
and remove it again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import importlib.metadata as md
import re
import types
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import pluggy

from . import hookspecs
from .params import SpecError, suggest, validate_params

__all__ = ["PluginInfo", "Registry", "RegistryError", "get_registry", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "physmodpo"
_KEY = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*$")


class RegistryError(SpecError):
    """Discovery failed, a name is unknown or a key is registered twice."""


@dataclass(frozen=True)
class PluginInfo:
    """One registered plugin.

    Attributes:
        kind: one of :data:`physmodpo_core.interfaces.KINDS`.
        name: lowercase kebab-case key, unique within its kind.
        factory: ``factory(params) -> plugin``, or a lazy ``"module:attribute"``.
        params: the params dataclass (``None`` when the plugin takes none).
        summary: one line for listings.
        distribution: the installed distribution that registered it (or ``"<inline>"``).
        version: that distribution's version.
        source: the module (or object) whose hook registered it.
    """

    kind: str
    name: str
    factory: Any
    params: type | None
    summary: str
    distribution: str
    version: str
    source: str

    def load_factory(self) -> Callable[[Any], Any]:
        if callable(self.factory):
            return self.factory
        mod_name, _, attr = str(self.factory).partition(":")
        try:
            mod = importlib.import_module(mod_name)
            return getattr(mod, attr)
        except (ImportError, AttributeError) as e:
            raise RegistryError(f"{self.kind} {self.name!r}: cannot load factory {self.factory!r} "
                                f"from distribution {self.distribution}: {e}") from None

    def default_params(self) -> Any:
        return validate_params(self.params, {}, where=f"{self.kind} {self.name}", plugin=self.name)


class Registry:
    """Holds the plugin manager and the registered plugins of every kind."""

    def __init__(self, *, entry_points: bool = True) -> None:
        self._pm = pluggy.PluginManager(hookspecs.PROJECT)
        self._pm.add_hookspecs(hookspecs)
        self._entry_points = entry_points
        self._loaded = False
        self._plugins: dict[str, dict[str, PluginInfo]] = {k: {} for k in hookspecs.HOOKS}
        self._dist_of: dict[int, tuple[str, str]] = {}

    # ------------------------------------------------------------------ loading
    def load(self) -> "Registry":
        """Discover and populate (idempotent)."""
        if self._loaded:
            return self
        if self._entry_points:
            self._load_entry_points()
        try:
            self._pm.check_pending()
        except pluggy.PluginValidationError as e:
            raise RegistryError(f"plugin {e.plugin!r} implements an unknown hook: {e}") from None
        self._loaded = True
        for plugin in self._pm.get_plugins():
            self._populate(plugin)
        return self

    def _load_entry_points(self) -> None:
        seen: set[tuple[str, str]] = set()
        for dist in md.distributions():
            dname = dist.metadata["Name"] or "?"
            for ep in dist.entry_points:
                if ep.group != ENTRY_POINT_GROUP or (dname, ep.value) in seen:
                    continue
                seen.add((dname, ep.value))
                try:
                    obj = ep.load()
                except Exception as e:  # a broken third-party plugin must be named, not crash opaquely
                    raise RegistryError(f"entry point {ep.name!r} = {ep.value!r} of distribution {dname}: "
                                        f"{type(e).__name__}: {e}") from None
                self._register_object(obj, f"{dname}:{ep.name}", (dname, dist.version))

    def _register_object(self, obj: Any, name: str, dist: tuple[str, str]) -> None:
        if self._pm.is_registered(obj):
            return
        self._pm.register(obj, name=name)
        self._dist_of[id(obj)] = dist

    def _populate(self, plugin: Any) -> None:
        dist, version = self._dist_of.get(id(plugin), ("<inline>", "0"))
        source = plugin.__name__ if isinstance(plugin, types.ModuleType) else type(plugin).__name__
        for kind, hook_name in hookspecs.HOOKS.items():
            for impl in getattr(self._pm.hook, hook_name).get_hookimpls():
                if impl.plugin is not plugin:
                    continue

                def register(name: str, *, factory: Any, params: type | None = None, summary: str = "",
                             _kind: str = kind) -> None:
                    self._add(PluginInfo(_kind, name, factory, params, summary, dist, version, source))

                impl.function(register=register)

    def _add(self, info: PluginInfo) -> None:
        if not _KEY.match(info.name):
            raise RegistryError(f"{info.kind} name {info.name!r} from {info.distribution} is not lowercase kebab-case")
        if info.params is not None and not dataclasses.is_dataclass(info.params):
            raise RegistryError(f"{info.kind} {info.name!r} from {info.distribution}: params must be a dataclass")
        if not (callable(info.factory) or (isinstance(info.factory, str) and ":" in info.factory)):
            raise RegistryError(f"{info.kind} {info.name!r}: factory must be callable or 'module:attribute'")
        existing = self._plugins[info.kind].get(info.name)
        if existing is not None:
            raise RegistryError(f"{info.kind} {info.name!r} is registered twice: by {existing.distribution} "
                                f"({existing.source}) and by {info.distribution} ({info.source})")
        self._plugins[info.kind][info.name] = info

    # ------------------------------------------------------------------ inline plugins
    def register_plugin(self, obj: Any, name: str | None = None, *, distribution: str = "<inline>") -> None:
        """Register an object or module implementing hooks (for tests and notebooks)."""
        self.load()
        self._register_object(obj, name or f"inline:{id(obj)}", (distribution, "0"))
        try:
            self._pm.check_pending()
        except pluggy.PluginValidationError as e:
            self.unregister_plugin(obj)
            raise RegistryError(f"plugin {name or obj!r} implements an unknown hook: {e}") from None
        try:
            self._populate(obj)
        except RegistryError:
            self.unregister_plugin(obj)
            raise

    def unregister_plugin(self, obj: Any) -> None:
        if self._pm.is_registered(obj):
            self._pm.unregister(obj)
        dist = self._dist_of.pop(id(obj), ("<inline>", "0"))[0]
        source = obj.__name__ if isinstance(obj, types.ModuleType) else type(obj).__name__
        for table in self._plugins.values():
            for key in [k for k, v in table.items() if v.source == source and v.distribution == dist]:
                del table[key]

    @contextlib.contextmanager
    def plugin_scope(self, obj: Any, name: str | None = None) -> Iterator["Registry"]:
        """Register ``obj`` for the duration of a ``with`` block, then always unregister it."""
        self.register_plugin(obj, name)
        try:
            yield self
        finally:
            self.unregister_plugin(obj)

    # ------------------------------------------------------------------ queries
    def kinds(self) -> tuple[str, ...]:
        return tuple(self._plugins)

    def names(self, kind: str) -> list[str]:
        self.load()
        self._check_kind(kind)
        return sorted(self._plugins[kind])

    def all(self, kind: str | None = None) -> list[PluginInfo]:
        self.load()
        kinds = [kind] if kind else list(self._plugins)
        for k in kinds:
            self._check_kind(k)
        return [self._plugins[k][n] for k in kinds for n in sorted(self._plugins[k])]

    def get(self, kind: str, name: str) -> PluginInfo:
        self.load()
        self._check_kind(kind)
        try:
            return self._plugins[kind][name]
        except KeyError:
            known = sorted(self._plugins[kind])
            raise RegistryError(f"unknown {kind} {name!r}{suggest(name, known)}; known: {', '.join(known) or 'none'}"
                                " (did you install the package that registers it?)") from None

    def find(self, name: str) -> list[PluginInfo]:
        """Every plugin called ``name``, of any kind."""
        self.load()
        return [t[name] for t in self._plugins.values() if name in t]

    def create(self, kind: str, name: str, params: dict | Any | None = None, *, where: str = "<spec>") -> Any:
        """Build a plugin from raw params (validated) or an instance of its params dataclass."""
        info = self.get(kind, name)
        if params is None or isinstance(params, dict):
            params = validate_params(info.params, params, where=where, key=f"{kind}.params", plugin=name)
        return info.load_factory()(params)

    def _check_kind(self, kind: str) -> None:
        if kind not in self._plugins:
            raise RegistryError(f"unknown plugin kind {kind!r}{suggest(kind, self._plugins)}; "
                                f"kinds: {', '.join(self._plugins)}")


_DEFAULT: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, discovered from entry points on first call."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Registry()
    return _DEFAULT.load()
