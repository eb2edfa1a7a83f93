"""Validation of plugin params against their declared dataclasses.

Each plugin declares its params as a dataclass with defaults. A spec's
``params:`` mapping is checked key by key: unknown keys (with a close match
suggested), wrong types and missing required fields are :class:`SpecError`.
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from typing import Any, Literal, Union

__all__ = ["SpecError", "validate_params", "params_to_dict", "describe_params", "suggest"]


class SpecError(ValueError):
    """A spec or its params are wrong; the message names the file, key and plugin."""


def suggest(word: str, options) -> str:
    """`` (did you mean 'x'?)`` for the closest option, or an empty string."""
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _type_name(tp: Any) -> str:
    if isinstance(tp, type):
        return tp.__name__
    return str(tp).replace("typing.", "")


def _check(value: Any, tp: Any, path: str) -> Any:
    """Return ``value`` coerced to ``tp`` (ints to floats, lists to tuples) or raise TypeError."""
    if tp is Any:
        return value
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _check(value, a, path)
            except TypeError as e:
                errors.append(str(e))
        raise TypeError(f"{path}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")
    if origin is Literal:
        if value not in args:
            raise TypeError(f"{path}: expected one of {list(args)}, got {value!r}{suggest(value, args)}")
        return value
    if origin in (list, tuple, typing.Sequence, typing.get_origin(typing.Sequence[int])):
        if not isinstance(value, (list, tuple)):
            raise TypeError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check(v, args[0], f"{path}[{i}]") for i, v in enumerate(value))
        if origin is tuple and args:
            if len(args) != len(value):
                raise TypeError(f"{path}: expected {len(args)} items, got {len(value)}")
            return tuple(_check(v, a, f"{path}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        item = args[0] if args else Any
        out = [_check(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin in (dict, typing.Mapping, typing.get_origin(typing.Mapping[str, int])):
        if not isinstance(value, dict):
            raise TypeError(f"{path}: expected a mapping, got {type(value).__name__} {value!r}")
        kt, vt = args if args else (Any, Any)
        return {_check(k, kt, f"{path} key"): _check(v, vt, f"{path}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, dict):
            raise TypeError(f"{path}: expected a mapping, got {type(value).__name__} {value!r}")
        return _build(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise TypeError(f"{path}: expected bool, got {type(value).__name__} {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise TypeError(f"{path}: expected int, got {type(value).__name__} {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{path}: expected float, got {type(value).__name__} {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise TypeError(f"{path}: expected str, got {type(value).__name__} {value!r}")
        return value
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise TypeError(f"{path}: expected {_type_name(tp)}, got {type(value).__name__} {value!r}")


def _build(cls: type, raw: dict, path: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in raw:
        if key not in fields:
            raise KeyError(f"{path}.{key}: unknown param{suggest(key, fields)}; known: {', '.join(fields) or 'none'}")
    kwargs = {}
    for name, f in fields.items():
        if name in raw:
            kwargs[name] = _check(raw[name], hints.get(name, Any), f"{path}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise KeyError(f"{path}.{name}: required param is missing")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{path}: {e}") from None


def validate_params(cls: type | None, raw: dict | None, *, where: str = "<spec>", key: str = "params",
                    plugin: str = "") -> Any:
    """Build an instance of the params dataclass ``cls`` from ``raw``.

    Raises :class:`SpecError` ``"{where}: {key}.x: ... [plugin {plugin}]"`` on any problem.
    A plugin without params (``cls is None``) accepts only an empty mapping.
    """
    raw = {} if raw is None else raw
    tag = f" [plugin {plugin}]" if plugin else ""
    if not isinstance(raw, dict):
        raise SpecError(f"{where}: {key}: expected a mapping, got {type(raw).__name__}{tag}")
    if cls is None:
        if raw:
            raise SpecError(f"{where}: {key}.{next(iter(raw))}: plugin takes no params{tag}")
        return None
    try:
        return _build(cls, raw, key)
    except (KeyError, TypeError) as e:
        msg = e.args[0] if e.args else str(e)
        raise SpecError(f"{where}: {msg}{tag}") from None


def params_to_dict(params: Any) -> dict:
    """Plain-data form of a params instance (tuples become lists), for YAML and JSON."""
    if params is None:
        return {}

    def plain(v):
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    return plain(params)


def describe_params(cls: type | None) -> list[dict]:
    """Field name, type and default of a params dataclass, for listings."""
    if cls is None:
        return []
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = None
        out.append({"name": f.name, "type": _type_name(hints.get(f.name, Any)),
                    "default": params_to_dict(default) if dataclasses.is_dataclass(default) else
                    (list(default) if isinstance(default, tuple) else default)})
    return out
