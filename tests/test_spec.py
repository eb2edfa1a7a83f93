import textwrap
from dataclasses import dataclass

import pytest

from physmodpo_core import Registry, SpecError, hookimpl
from physmodpo_core.spec import load_spec, parse_spec, resolve_spec, spec_with_overrides


@dataclass(frozen=True)
class KP:
    kp: float = 100.0
    mode: str = "full"


class FakeTrackerForSpec:
    name = "spec-tracker"

    def __init__(self, params):
        self.params = params


class SpecPlugins:
    @hookimpl
    def physmodpo_register_trackers(self, register):
        register("spec-tracker", factory=FakeTrackerForSpec, params=KP, summary="spec test tracker")


@pytest.fixture
def reg():
    r = Registry()  # built-ins + this test's tracker
    plug = SpecPlugins()
    with r.plugin_scope(plug):
        yield r


def write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_resolves_with_defaults_and_versions(tmp_path, reg):
    p = write(tmp_path, """
        name: t
        seed: 3
        embodiment: smpl
        tracker: {name: spec-tracker, params: {kp: 50}}
        training: {rounds: 2, k: 4}
    """)
    r = resolve_spec(load_spec(p), reg)
    d = r.to_dict()
    assert d["tracker"]["params"] == {"kp": 50.0, "mode": "full"}
    assert d["embodiment"]["distribution"] == "physmodpo"
    assert d["training"]["rounds"] == 2 and d["training"]["beta"] == 20.0
    assert r.build("tracker", reg).params.kp == 50.0


@pytest.mark.parametrize("text,needle", [
    ("tracker: {name: spec-tracker, params: {kpp: 1}}", "tracker.params.kpp: unknown param (did you mean 'kp'?)"),
    ("tracker: {name: spec-tracker, params: {kp: fast}}", "tracker.params.kp: expected float"),
    ("tracker: {name: spec-trackr}", "tracker.name: unknown tracker 'spec-trackr' (did you mean 'spec-tracker'?)"),
    ("trackr: {name: spec-tracker}", "trackr: unknown key (did you mean 'tracker'?)"),
    ("tracker: {name: spec-tracker, parms: {}}", "tracker.parms: unknown key (did you mean 'params'?)"),
    ("training: {rounds: three}", "training.rounds: expected int"),
    ("training: {betta: 2}", "training.betta: unknown param (did you mean 'beta'?)"),
    ("training: {k: 1}", "training:"),
    ("rewards: {name: x}", "rewards: expected a list"),
    ("- a\n- b", "a spec must be a YAML mapping"),
    ("tracker: {name: spec-tracker\n", "malformed YAML"),
])
def test_errors_name_file_and_key(tmp_path, reg, text, needle):
    p = write(tmp_path, text + "\n")
    with pytest.raises(SpecError) as e:
        resolve_spec(load_spec(p), reg)
    msg = str(e.value)
    assert msg.startswith(str(p)), msg
    assert needle in msg, msg
    assert "\n" not in msg


def test_plugin_named_in_param_errors(tmp_path, reg):
    p = write(tmp_path, "tracker: {name: spec-tracker, params: {kp: [1]}}\n")
    with pytest.raises(SpecError, match=r"\[plugin spec-tracker\]"):
        resolve_spec(load_spec(p), reg)


def test_duplicate_rewards_rejected():
    with pytest.raises(SpecError, match="listed twice"):
        parse_spec({"rewards": [{"name": "a"}, {"name": "a"}]}, "x.yaml")


def test_missing_file():
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec("/nonexistent/spec.yaml")


def test_overrides_swap_slot_and_set_values():
    raw = {"tracker": {"name": "a", "params": {"kp": 1}}, "training": {"beta": 20.0}}
    out = spec_with_overrides(raw, {"tracker": "b", "training.beta": 5.0})
    assert out["tracker"] == {"name": "b"} and out["training"]["beta"] == 5.0
    assert raw["tracker"]["name"] == "a"  # the original is untouched
