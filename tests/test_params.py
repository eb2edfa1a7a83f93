from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest

from physmodpo_core.params import SpecError, describe_params, params_to_dict, validate_params


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0


@dataclass(frozen=True)
class P:
    steps: int = 10
    rate: float = 0.5
    name: str = "x"
    flag: bool = False
    mode: Literal["fast", "slow"] = "fast"
    joints: tuple[str, ...] = ("a", "b")
    limit: Optional[float] = None
    inner: Inner = field(default_factory=Inner)


def test_defaults_and_coercion():
    p = validate_params(P, {"rate": 2, "joints": ["x"], "inner": {"gain": 3}})
    assert p.rate == 2.0 and isinstance(p.rate, float)
    assert p.joints == ("x",)
    assert p.inner == Inner(3.0)
    assert validate_params(P, None) == P()


@pytest.mark.parametrize("raw,needle", [
    ({"stpes": 3}, "did you mean 'steps'"),
    ({"steps": 1.5}, "expected int"),
    ({"steps": True}, "expected int"),
    ({"flag": "yes"}, "expected bool"),
    ({"mode": "fsat"}, "did you mean 'fast'"),
    ({"joints": "a"}, "expected a list"),
    ({"limit": "high"}, "params.limit"),
    ({"inner": {"gian": 1}}, "params.inner.gian"),
])
def test_errors_name_file_key_and_plugin(raw, needle):
    with pytest.raises(SpecError) as e:
        validate_params(P, raw, where="spec.yaml", key="tracker.params", plugin="my-plugin")
    msg = str(e.value)
    assert msg.startswith("spec.yaml: ")
    assert "[plugin my-plugin]" in msg
    assert needle in msg
    assert "\n" not in msg


def test_no_params_plugin_rejects_params():
    assert validate_params(None, {}) is None
    with pytest.raises(SpecError, match="takes no params"):
        validate_params(None, {"x": 1}, where="f.yaml", plugin="p")


def test_round_trip_and_describe():
    p = P(joints=("q",), inner=Inner(2.0))
    assert validate_params(P, params_to_dict(p)) == p
    rows = {r["name"]: r for r in describe_params(P)}
    assert rows["joints"]["default"] == ["a", "b"]
    assert rows["inner"]["default"] == {"gain": 1.0}
    assert rows["mode"]["type"].startswith("Literal")
