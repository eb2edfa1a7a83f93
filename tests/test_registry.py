import subprocess
import sys
import types
from dataclasses import dataclass

import pytest

from physmodpo_core import Registry, RegistryError, hookimpl
from physmodpo_core.registry import get_registry


@dataclass(frozen=True)
class GainParams:
    gain: float = 1.0


class GainReward:
    name = "gain-reward"
    worst = -1.0

    def __init__(self, params):
        self.params = params

    def score(self, results, conditions):
        return [self.params.gain for _ in results]


def _module(name, **hooks):
    mod = types.ModuleType(name)
    for k, v in hooks.items():
        setattr(mod, k, v)
    return mod


def _reward_plugin(name="gain-reward", factory=GainReward, modname="test_reward_mod"):
    @hookimpl
    def physmodpo_register_rewards(register):
        register(name, factory=factory, params=GainParams, summary="test reward")

    return _module(modname, physmodpo_register_rewards=physmodpo_register_rewards)


def test_builtins_come_from_entry_points():
    reg = get_registry()
    smpl = reg.get("embodiment", "smpl")
    assert smpl.distribution == "physmodpo"
    assert smpl.source == "physmodpo_plugins.embodiments.smpl"


def test_load_is_idempotent():
    reg = Registry()
    a = [i.name for i in reg.load().all()]
    b = [i.name for i in reg.load().all()]
    assert a == b


def test_inline_plugin_scope_always_unregisters():
    reg = Registry(entry_points=False)
    mod = _reward_plugin()
    with pytest.raises(RuntimeError):
        with reg.plugin_scope(mod):
            r = reg.create("reward", "gain-reward", {"gain": 2})
            assert r.params.gain == 2.0
            raise RuntimeError("boom")
    assert reg.names("reward") == []


def test_duplicate_name_names_both_distributions():
    reg = Registry(entry_points=False)
    reg.register_plugin(_reward_plugin(modname="first_mod"), distribution="dist-one")
    with pytest.raises(RegistryError) as e:
        reg.register_plugin(_reward_plugin(modname="second_mod"), distribution="dist-two")
    assert "registered twice" in str(e.value)
    assert "dist-one" in str(e.value) and "dist-two" in str(e.value)
    assert reg.names("reward") == ["gain-reward"]  # the first stays, nothing overwritten


def test_duplicate_against_builtin():
    reg = Registry()

    @hookimpl
    def physmodpo_register_embodiments(register):
        register("smpl", factory=GainReward)

    with pytest.raises(RegistryError, match=r"by physmodpo .* and by <inline>"):
        reg.register_plugin(_module("dup_smpl", physmodpo_register_embodiments=physmodpo_register_embodiments))


def test_unknown_hook_rejected_by_check_pending():
    reg = Registry(entry_points=False)

    @hookimpl
    def physmodpo_register_widgets(register):
        pass

    with pytest.raises(RegistryError, match="unknown hook"):
        reg.register_plugin(_module("widgets", physmodpo_register_widgets=physmodpo_register_widgets))


@pytest.mark.parametrize("bad", ["Gain", "gain_reward", "-x", "a--b"])
def test_names_must_be_kebab_case(bad):
    reg = Registry(entry_points=False)
    with pytest.raises(RegistryError, match="kebab-case"):
        reg.register_plugin(_reward_plugin(name=bad))
    assert reg.names("reward") == []


def test_unknown_name_suggests_close_match():
    reg = Registry(entry_points=False)
    with reg.plugin_scope(_reward_plugin()):
        with pytest.raises(RegistryError, match="did you mean 'gain-reward'"):
            reg.get("reward", "gain-rewrd")
        with pytest.raises(RegistryError, match="unknown plugin kind 'rewards'.*did you mean 'reward'"):
            reg.names("rewards")


def test_lazy_factory_is_imported_only_on_create():
    reg = Registry(entry_points=False)
    mod = _reward_plugin(factory="physmodpo_example_reward_missing_module:Thing", modname="lazy_mod")
    with reg.plugin_scope(mod):
        info = reg.get("reward", "gain-reward")
        assert info.factory == "physmodpo_example_reward_missing_module:Thing"
        with pytest.raises(RegistryError, match="cannot load factory"):
            reg.create("reward", "gain-reward")


def test_import_and_discovery_load_nothing_heavy():
    code = ("import sys, physmodpo_core; physmodpo_core.get_registry().all(); "
            "heavy = [m for m in ('torch', 'mujoco', 'pybullet') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
