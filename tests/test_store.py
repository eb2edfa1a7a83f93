"""RunStore.bind_spec: a stored spec matches the same spec, a changed one is refused, and a setting
added later at its default does not invalidate old runs."""

import json

import pytest

from physmodpo_core.store import RunMismatch, RunStore


def _spec(**training):
    return {"name": "x", "seed": 0, "tracker": {"name": "mujoco-wbc", "params": {}},
            "training": {"rounds": 1, "steps": 20, **training}}


def test_same_spec_binds_and_a_changed_one_is_refused(tmp_path):
    store = RunStore(tmp_path)
    store.bind_spec(_spec())
    store.bind_spec(_spec())
    with pytest.raises(RunMismatch, match="training"):
        store.bind_spec(_spec(steps=30))


def test_a_setting_missing_from_an_old_run_counts_as_its_default(tmp_path):
    store = RunStore(tmp_path)
    (tmp_path / "spec.json").write_text(json.dumps(_spec()))  # written before max_epochs existed
    store.bind_spec(_spec(max_epochs=0.0))  # the default: the same run
    with pytest.raises(RunMismatch):
        store.bind_spec(_spec(max_epochs=25.0))
