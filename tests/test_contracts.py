"""The contract suite over every registered plugin (built-ins, installed third-party packages, and the
example plugin from examples/ even when it is not installed)."""

import pytest

from physmodpo_core.registry import Registry
from physmodpo_core.testing import checks_for, parametrize_plugins, run_checks


def _registry():
    import sys

    from conftest import EXAMPLE_REWARD

    reg = Registry().load()
    if "upright" not in reg.names("reward"):
        sys.path.insert(0, str(EXAMPLE_REWARD))
        import physmodpo_example_reward

        reg.register_plugin(physmodpo_example_reward, "examples:upright", distribution="physmodpo-example-reward")
    return reg


REGISTRY = _registry()
ARGNAMES, VALUES, IDS = parametrize_plugins(REGISTRY)


@pytest.mark.parametrize(ARGNAMES, VALUES, ids=IDS)
def test_contract(info, check_fn):
    from physmodpo_core.testing import build_plugin

    check_fn(build_plugin(info, REGISTRY), info)


def test_every_kind_has_checks_and_every_plugin_is_covered():
    for kind in REGISTRY.kinds():
        assert checks_for(kind), f"no contract checks for {kind}"
    covered = {i.split("-check_")[0] for i in IDS}
    for info in REGISTRY.all():
        assert f"{info.kind}[{info.name}]" in covered
    assert "reward[upright]" in covered


def test_run_checks_reports_failures_without_raising():
    info = REGISTRY.get("reward", "upright")

    class Broken:
        name = "upright"
        worst = float("nan")

        def score(self, results, conditions):
            return [float("nan")] * len(results)

    from physmodpo_core.testing import _BUILT

    key = (info.kind, info.name, id(REGISTRY))
    saved = _BUILT.get(key)
    _BUILT[key] = Broken()
    try:
        outcomes = run_checks(info, REGISTRY)
    finally:
        if saved is None:
            _BUILT.pop(key)
        else:
            _BUILT[key] = saved
    failed = {o.check for o in outcomes if not o.passed}
    assert {"check_scores_shape_and_finite", "check_failed_track_gets_worst"} <= failed
