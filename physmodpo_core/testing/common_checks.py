"""Checks that apply to every kind."""

from __future__ import annotations

from ..interfaces import KINDS
from ..params import params_to_dict, validate_params
from . import check


def check_params_round_trip(plugin, info):
    """Default params -> plain data -> validated params gives the same values."""
    raw = params_to_dict(info.default_params())
    again = validate_params(info.params, raw, where="round-trip", plugin=info.name)
    assert params_to_dict(again) == raw, f"params do not round-trip: {raw} -> {params_to_dict(again)}"


def check_name_matches_registry(plugin, info):
    """The built plugin reports the key it was registered under."""
    assert getattr(plugin, "name", None) == info.name, \
        f"plugin.name is {getattr(plugin, 'name', None)!r}, registered as {info.name!r}"


for _kind in KINDS:
    check(_kind)(check_params_round_trip)
    check(_kind)(check_name_matches_registry)
