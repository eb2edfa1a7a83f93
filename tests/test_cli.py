import json
import subprocess
import sys

import pytest


def run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "physmodpo_cli.main", *args], capture_output=True, text=True,
                          env=env, timeout=120)


def test_version(cli_env):
    r = run("--version", env=cli_env)
    assert r.returncode == 0 and r.stdout.startswith("physmodpo ")


def test_plugins_list_json_lists_builtins_by_kind(cli_env):
    r = run("plugins", "list", "--json", env=cli_env)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert set(data) == {"embodiment", "generator", "tracker", "reward", "selector"}
    smpl = next(p for p in data["embodiment"] if p["name"] == "smpl")
    assert smpl["distribution"] == "physmodpo" and isinstance(smpl["params"], list)


def test_plugins_list_text_and_kind_filter(cli_env):
    r = run("plugins", "list", "--kind", "embodiment", env=cli_env)
    assert r.returncode == 0 and "smpl" in r.stdout
    r = run("plugins", "list", "--kind", "embodimnt", env=cli_env)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "did you mean 'embodiment'" in r.stderr


@pytest.mark.parametrize("args,needle", [
    (("plugins", "check", "smpll"), "did you mean 'smpl'"),
    (("spec", "validate", "/nonexistent.yaml"), "no such spec file"),
])
def test_bad_input_is_one_line_exit_2(cli_env, args, needle):
    r = run(*args, env=cli_env)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr
    assert r.stderr.strip().count("\n") == 0, r.stderr
    assert "Traceback" not in r.stderr


def test_spec_validate_and_show(tmp_path, cli_env):
    p = tmp_path / "s.yaml"
    p.write_text("name: demo\nembodiment: {name: smpl}\ntraining: {rounds: 1, k: 4}\n")
    r = run("spec", "validate", str(p), env=cli_env)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
    r = run("spec", "show", str(p), "--json", env=cli_env)
    d = json.loads(r.stdout)
    assert d["embodiment"]["version"] and d["training"]["k"] == 4
    p.write_text("embodiment: {name: smpl, params: {densty: 3}}\n")
    r = run("spec", "validate", str(p), env=cli_env)
    assert r.returncode == 2 and str(p) in r.stderr and "embodiment.params.densty" in r.stderr
