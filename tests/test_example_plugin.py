"""The example third-party package is discovered after a plain pip install, with no other change."""

import json
import os
import subprocess
import sys

from conftest import EXAMPLE_REWARD


def test_installed_example_appears_in_plugins_list(tmp_path):
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                        "--no-index", "--target", str(target), str(EXAMPLE_REWARD)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    env = dict(os.environ, PYTHONPATH=str(target))
    r = subprocess.run([sys.executable, "-m", "physmodpo_cli.main", "plugins", "list", "--json", "--kind", "reward"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    rewards = {p["name"]: p for p in json.loads(r.stdout)["reward"]}
    assert rewards["upright"]["distribution"] == "physmodpo-example-reward"
    # and without the install it is not there
    r = subprocess.run([sys.executable, "-m", "physmodpo_cli.main", "plugins", "list", "--json", "--kind", "reward"],
                       capture_output=True, text=True, timeout=120)
    installed_here = "upright" in {p["name"] for p in json.loads(r.stdout)["reward"]}
    assert installed_here == _example_installed_in_env()


def _example_installed_in_env() -> bool:
    """Whether the example is installed in this environment (asked in a clean interpreter: the test
    session itself may have the example's source folder on sys.path)."""
    code = ("from importlib.metadata import distribution, PackageNotFoundError\n"
            "try:\n    distribution('physmodpo-example-reward'); print(1)\n"
            "except PackageNotFoundError:\n    print(0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd="/")
    return r.stdout.strip() == "1"
