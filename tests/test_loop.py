"""The PhysMoDPO loop end to end on a tiny spec: rounds, resume, evaluation table, ablation, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

TINY = {
    "name": "tiny",
    "seed": 0,
    "embodiment": {"name": "smpl"},
    "generator": {"name": "omnicontrol"},
    "tracker": {"name": "mujoco-wbc"},
    "rewards": [{"name": "track"}, {"name": "slide"}, {"name": "m2t"}, {"name": "control"}],
    "selector": {"name": "dominance"},
    "data": {"train_split": "train", "n_prompts": 3, "max_frames": 30, "control_density": 0.3},
    "training": {"rounds": 1, "k": 3, "batch_size": 2, "steps": 2, "warmup_steps": 1, "sample_steps": 4},
    "evaluation": {"split": "test", "n_prompts": 2, "batch_size": 2, "diversity_pairs": 4, "videos": 0},
}


def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "physmodpo_cli.main", *args], capture_output=True, text=True,
                          env=env, timeout=600)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory, cli_env_module):
    d = tmp_path_factory.mktemp("loop")
    spec = d / "tiny.yaml"
    spec.write_text(yaml.safe_dump(TINY))
    out = d / "run"
    r = cli("run", str(spec), "--out", str(out), env=cli_env_module)
    return spec, out, r


@pytest.fixture(scope="module")
def cli_env_module():
    import os

    return dict(os.environ, PYTHONHASHSEED="0")


def test_run_writes_every_stage_and_the_table(tiny_run):
    spec, out, r = tiny_run
    assert r.returncode == 0, r.stderr[-3000:]
    for rel in ("spec.json", "prompts.json", "summary.json", "round-1/samples.npz", "round-1/scores.json",
                "round-1/pairs.json", "round-1/history.json", "round-1/generator.safetensors",
                "round-1/sft-generator.safetensors", "eval/table.md", "eval/table.json"):
        assert (out / rel).exists(), rel
    assert len(list((out / "round-1" / "tracks").glob("*.npz"))) == 3 * 3
    table = json.loads((out / "eval" / "table.json").read_text())["rows"]
    assert {"real", "baseline", "base", "sft", "physmodpo-r1"} <= set(table)
    for row in table.values():
        assert 0.0 <= row["success"] <= 1.0
    assert "| physmodpo-r1 |" in r.stdout and "R@3" in r.stdout
    summary = json.loads((out / "summary.json").read_text())["rounds"][0]
    assert summary["prompts"] == 3 and 0 <= summary["pairs"] <= 3
    assert set(summary["seconds"]) >= {"sampling", "tracking", "scoring", "training"}
    scores = json.loads((out / "round-1" / "scores.json").read_text())
    assert set(scores["scores"]) == {"track", "slide", "m2t", "control"}
    assert all(len(v) == 9 for v in scores["scores"].values())


def test_rerun_resumes_without_redoing_work(tiny_run, cli_env_module):
    spec, out, first = tiny_run
    assert first.returncode == 0
    files = sorted(p for p in out.rglob("*") if p.is_file() and "eval" not in p.parts)
    before = {p: p.stat().st_mtime_ns for p in files if p.name != "spec.json"}
    r = cli("run", str(spec), "--out", str(out), "--no-evaluate", env=cli_env_module)
    assert r.returncode == 0, r.stderr[-2000:]
    after = {p: p.stat().st_mtime_ns for p in before}
    changed = [str(p.relative_to(out)) for p in before if after[p] != before[p] and p.name != "summary.json"]
    assert not changed, f"resumed run rewrote {changed}"


def test_a_different_spec_is_refused_in_the_same_directory(tiny_run, cli_env_module, tmp_path):
    spec, out, first = tiny_run
    other = dict(TINY, training=dict(TINY["training"], beta=5.0))
    p = tmp_path / "other.yaml"
    p.write_text(yaml.safe_dump(other))
    r = cli("run", str(p), "--out", str(out), "--no-evaluate", env=cli_env_module)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "different spec" in r.stderr


@pytest.mark.parametrize("args, needle", [
    (["run", "missing.yaml"], "no such spec file"),
    (["ablate", "configs/quickstart.yaml", "--swap", "nonsense"], "expected KEY=VALUE1,VALUE2"),
    (["ablate", "configs/quickstart.yaml", "--swap", "tracker=no-such-tracker"], "no-such-tracker"),
    (["evaluate", "."], "not a run directory"),
])
def test_bad_input_is_one_line_exit_2(args, needle, cli_env_module, tmp_path):
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-m", "physmodpo_cli.main", *args], capture_output=True, text=True,
                       cwd=root, env=cli_env_module, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and needle in r.stderr


def test_standing_reference_stands_where_the_targets_start():
    from physmodpo_core.data.dataset import load_default
    from physmodpo_core.evaluate_run import standing_reference
    from physmodpo_core.types import Condition

    clip = load_default("test")[0]
    mask = np.zeros((20, 24), bool)
    mask[5, 0] = True
    targets = np.zeros((20, 24, 3))
    targets[5, 0] = [1.5, -2.0, 0.9]
    ref = standing_reference(Condition("stand", 20, targets=targets, mask=mask, id="c"), clip)
    assert ref.n_frames == 20
    assert np.allclose(ref.root_pos[:, :2], [1.5, -2.0])
    assert np.allclose(np.diff(ref.positions, axis=0), 0.0)


def test_ablate_runs_each_variant_and_shares_what_it_cannot_change(tiny_run, cli_env_module, tmp_path):
    spec, _, first = tiny_run
    assert first.returncode == 0
    out = tmp_path / "abl"
    r = cli("ablate", str(spec), "--swap", "training.beta=5,50", "--out", str(out), env=cli_env_module)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| beta=5 |" in r.stdout and "| beta=50 |" in r.stdout and "| base |" in r.stdout
    a, b = out / "beta=5", out / "beta=50"
    # same prompts and seeds: the first round's candidates are the very same file, training differs
    assert (a / "round-1" / "samples.npz").stat().st_ino == (b / "round-1" / "samples.npz").stat().st_ino
    assert json.loads((a / "spec.json").read_text())["training"]["beta"] == 5.0
    assert json.loads((b / "spec.json").read_text())["training"]["beta"] == 50.0
    assert (out / "ablation.md").exists()
