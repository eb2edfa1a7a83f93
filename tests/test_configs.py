"""Every spec in configs/ parses; every plugin it names is registered, except those of later issues."""

from pathlib import Path

import pytest

from physmodpo_core.registry import get_registry
from physmodpo_core.spec import load_spec, resolve_spec

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").rglob("*.yaml"))
# Plugins whose issues have not landed yet (loop: issue 4; text-to-motion: issue 5).
# Remove a name here when its plugin lands: the test then requires the specs to resolve fully.
PENDING: set = set()


@pytest.mark.parametrize("path", CONFIGS, ids=[str(p.relative_to(p.parents[1])) for p in CONFIGS])
def test_config_parses_and_resolves(path):
    spec = load_spec(path)
    reg = get_registry()
    missing = {(s.kind, s.name) for s in spec.iter_slots() if s.name not in reg.names(s.kind)}
    assert missing <= PENDING, f"{path.name} names unknown plugins {missing - PENDING}"
    if not missing:
        resolve_spec(spec, reg)


def test_pending_plugins_are_really_absent():
    reg = get_registry()
    landed = {(k, n) for k, n in PENDING if n in reg.names(k)}
    assert not landed, f"remove {landed} from PENDING: they are registered now"
