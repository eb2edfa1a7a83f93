"""Shared fixtures. Tests run single-threaded: torch and BLAS are limited to one thread."""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE_REWARD = ROOT / "examples" / "physmodpo-example-reward"


def pytest_configure(config):
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


@pytest.fixture(scope="session")
def example_reward_module():
    """The example third-party plugin module, importable from its source folder."""
    sys.path.insert(0, str(EXAMPLE_REWARD))
    try:
        import physmodpo_example_reward

        yield physmodpo_example_reward
    finally:
        sys.path.remove(str(EXAMPLE_REWARD))


@pytest.fixture(scope="session")
def smpl():
    """The default SMPL embodiment (built once per test session)."""
    from physmodpo_core import get_registry

    return get_registry().create("embodiment", "smpl", {})


@pytest.fixture(scope="session")
def embedded_clip():
    """``embedded_clip(name, n_frames)``: the first frames of a named clip of the embedded test split."""
    from physmodpo_core.data.dataset import load_default

    clips = {}

    def get(name: str, n_frames: int):
        if not clips:
            clips.update((m.name, m) for m in load_default("test"))
        return clips[name].slice(0, n_frames)

    return get


@pytest.fixture
def cli_env():
    """Environment for running the installed `physmodpo` command in a subprocess."""
    env = dict(os.environ)
    env["PYTHONHASHSEED"] = "0"
    return env
