"""`physmodpo track` and `physmodpo render` end to end on short clips."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "physmodpo_cli.main", *args], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    import os

    env = dict(os.environ, PYTHONHASHSEED="0", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    out = tmp_path_factory.mktemp("track") / "out"
    r = run("track", "default", "--split", "test", "--limit", "2", "--max-frames", "20", "--out", str(out),
            "--video", "1", "--workers", "2", "--no-progress", env=env)
    return r, out


def test_track_writes_results_summary_and_video(tracked):
    from physmodpo_core.trackio import load_track_result

    r, out = tracked
    assert r.returncode == 0, r.stderr
    files = sorted(out.glob("*.npz"))
    assert len(files) == 2 and files[0].name.startswith("0000_")
    res = load_track_result(files[0])
    assert res.reference.n_frames == 20 and res.info["embodiment"] == "smpl"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clips"] == 2 and summary["workers"] == 2 and len(summary["rows"]) == 2
    assert {"clip", "frames", "success", "reason", "mean_body_error_cm", "max_body_error_cm",
            "wall_seconds"} <= set(summary["rows"][0])
    assert "mean cm" in r.stdout and summary["rows"][0]["clip"][:30] in r.stdout
    videos = list((out / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0


@pytest.mark.parametrize("layout,suffix", [("side", ".mp4"), ("overlay", ".gif")])
def test_render_a_result(tracked, cli_env, tmp_path, layout, suffix):
    import imageio.v3 as iio

    from physmodpo_core.trackio import load_track_result

    _, out = tracked
    src = sorted(out.glob("*.npz"))[0]
    dest = tmp_path / f"r{suffix}"
    r = run("render", str(src), "--out", str(dest), "--layout", layout, "--width", "96", "--height", "64",
            env=cli_env)
    assert r.returncode == 0, r.stderr
    frames = iio.imread(dest)
    n = max(load_track_result(src).reference.n_frames, 1)
    assert frames.shape[1:3] == (64, 96)
    assert frames.shape[0] == (n if suffix == ".mp4" else (n + 1) // 2)


@pytest.mark.parametrize("embodiment", ["smpl", "unitree-g1", "unitree-h1"])
def test_render_a_motion_clip(cli_env, tmp_path, embodiment):
    """The robots' MJCF take their geoms' sizes from default classes, and the H1's light targets
    its torso: the side-by-side copies keep both working."""
    import imageio.v3 as iio

    dest = tmp_path / "clip.mp4"
    r = run("render", "default", "--clip", "0", "--max-frames", "8", "--out", str(dest), "--width", "64",
            "--height", "48", "--embodiment", embodiment, env=cli_env)
    assert r.returncode == 0, r.stderr
    frames = iio.imread(dest)
    assert frames.shape[0] == 8 and frames.std() > 1.0  # a picture, not a blank


@pytest.mark.parametrize("args,needle", [
    (("track", "/nonexistent.npz"), "no such file"),
    (("track", "default", "--tracker", "mujoco-wbcc"), "did you mean 'mujoco-wbc'"),
    (("track", "default", "--workers", "0"), "--workers"),
    (("track", __file__), "not a motion file"),
    (("track", "default", "--set", "no_such_param=1"), "unknown param"),
    (("track", "default", "--set", "lookahead_samples"), "key=value"),
    (("track", "default", "--emb-set", "torque_scale=strong"), "expected float"),
    (("track", "default", "--tracker", "mujoco-hover"), "give --control"),
    (("track", "default", "--control", "nose"), "unknown control joint 'nose'"),
    (("track", "default", "--control", "head", "--embodiment", "unitree-g1"), "no keypoint for the SMPL joint 'head'"),
    (("track", "default", "--control", "pelvis", "--control-density", "0"), "--control-density"),
    (("render", "default", "--out", "x.avi"), ".mp4 or .gif"),
    (("render", "default", "--clip", "no-such-clip", "--out", "x.mp4"), "no such clip"),
])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(cli_env, tmp_path, args, needle):
    out = tmp_path / "out"
    extra = ("--out", str(out)) if args[0] == "track" else ()
    r = subprocess.run([sys.executable, "-m", "physmodpo_cli.main", *args, *extra], capture_output=True, text=True,
                       env=cli_env, timeout=120, cwd=tmp_path if args[0] == "render" else None)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and needle in r.stderr and r.stderr.startswith("error: ")
    assert not out.exists() and not (tmp_path / "x.mp4").exists()


def test_flags_beside_a_spec_swap_its_plugins_and_keep_its_params(cli_env, tmp_path):
    """``--embodiment`` and ``--tracker`` replace the spec's plugins, the params written in the spec
    stay, and ``--set`` goes over them."""
    from pathlib import Path

    spec = Path(__file__).resolve().parents[1] / "configs" / "track-lookahead.yaml"
    out = tmp_path / "out"
    r = run("track", "default", "--split", "test", "--limit", "1", "--max-frames", "4", "--spec", str(spec),
            "--embodiment", "unitree-g1", "--tracker", "pybullet-wbc", "--set", "lookahead_samples=2",
            "--out", str(out), "--no-progress", env=cli_env)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["embodiment"] == {"name": "unitree-g1", "params": {}}
    assert summary["tracker"] == {"name": "pybullet-wbc", "params": {"lookahead_samples": 2, "w_angmom": 10}}


@pytest.mark.parametrize("embodiment,joints", [("smpl", "pelvis,left_wrist"), ("unitree-h1", "cross")])
def test_masked_tracking_from_the_command_line(cli_env, tmp_path, embodiment, joints):
    """``--control`` gives each clip a condition at its own joints' positions (a robot's keypoints for
    them): what ``mujoco-hover`` follows, and the control error it reaches is in the table."""
    out = tmp_path / "out"
    r = run("track", "default", "--split", "test", "--limit", "1", "--max-frames", "20", "--tracker", "mujoco-hover",
            "--embodiment", embodiment, "--control", joints, "--control-density", "0.5", "--out", str(out),
            "--no-progress", env=cli_env)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["control"] == {"joints": joints, "density": 0.5}
    row = summary["rows"][0]
    assert row["success"] and 0.0 <= row["control_error_cm"] < 5.0
    assert "control cm" in r.stdout
