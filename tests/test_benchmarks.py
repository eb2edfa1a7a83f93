"""The benchmark scripts run and print their tables (tiny runs: one short clip, one process).

The figures themselves are not checked here (they are machine-dependent; see each script's
docstring); only that the tables and the speed ratios come out and that bad input is refused.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    return subprocess.run([sys.executable, str(BENCH / script), *args], capture_output=True, text=True,
                          env=env, timeout=300, cwd=BENCH)


def test_track_real_prints_quality_and_speed_tables():
    r = _run("track_real.py", "--limit", "1", "--no-deepmimic", "--implausible", "0", "--pool", "0",
             "--set", "control_hz=60")  # (the default: the same tracker, named through --set)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "tracker params: control_hz=60" in r.stdout
    assert "== mujoco-wbc on smpl ==" in r.stdout and "ALL non-acrobatic" in r.stdout
    row = next(line for line in r.stdout.splitlines() if line.startswith("mujoco-wbc/smpl"))
    numbers = [float(x) for x in row.split()[1:]]
    tracked, wall, realtime, physics, per_physics, replay, per_replay, standing, per_standing, _ = numbers
    assert tracked > 0 and realtime > 0 and physics > 0 and replay > 0 and standing > 0
    assert per_physics > 1 and per_replay > 0 and per_standing > 0  # the tracker costs its physics and more
    assert "first track in the process" in r.stdout


def test_track_real_refuses_a_bad_tracker_param_before_tracking():
    for bad in ("nope=1", "lookahead_samples=-1", "lookahead"):
        r = _run("track_real.py", "--limit", "1", "--no-deepmimic", "--set", bad)
        assert r.returncode != 0
        assert "==" not in r.stdout and len(r.stderr.strip().splitlines()) == 1, (bad, r.stderr)


def test_quick_eval_prints_the_table_and_refuses_bad_embodiment_params():
    r = _run("quick_eval.py", "--only", "bow", "--seconds", "1")
    assert r.returncode == 0, r.stderr[-2000:]
    assert re.search(r"^ALL\s+2\s+", r.stdout, re.M)
    # the mean error over all clips and over the clips held: the same where both bows are held
    assert "held cm" in r.stdout.splitlines()[0]
    _, clips, success, mean, held, _, local = next(line for line in r.stdout.splitlines()
                                                   if line.startswith("ALL")).split()
    assert float(success) == 1.0 and held == mean
    assert 0.0 < float(local) < 5.0  # (a bow's pose, within a few cm)
    assert re.search(r"cost [0-9.]+x the simulator's own time", r.stdout)
    assert "lookahead:" not in r.stdout  # (reactive: no rollouts to count)
    la = _run("quick_eval.py", "--only", "bow", "--seconds", "0.5", "--set", "lookahead_samples=2",
              "--set", "lookahead_horizon=0.1", "--set", "lookahead_tolerance=0")
    assert la.returncode == 0, la.stderr[-2000:]
    m = re.search(r"^lookahead: (\d+) control steps simulated in rollouts, ([0-9.]+) per", la.stdout, re.M)
    assert m and int(m.group(1)) > 0 and float(m.group(2)) > 0
    bad = _run("quick_eval.py", "--only", "bow", "--emb-set", "no_such_param=1")
    assert bad.returncode != 0
    assert bad.stderr.strip().splitlines()[-1].startswith("--emb-set:") and "no_such_param" in bad.stderr


def test_the_held_mean_leaves_the_failed_clips_out():
    code = ("from quick_eval import held_mean; "
            "print(held_mean([0.02, 0.30, 0.04], [True, False, True]), held_mean([0.3], [False]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=BENCH, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split() == ["3.0", "-"]


def test_reference_feasibility_covers_the_deepmimic_clips():
    """``--deepmimic`` adds PyBullet's non-acrobatic DeepMimic clips, each its own row; the walk's
    first half second already holds frames that no friction-cone forces at its planted soles carry."""
    r = _run("reference_feasibility.py", "--deepmimic", "--only", "deepmimic-walk", "--seconds", "0.5")
    assert r.returncode == 0, r.stderr[-2000:]
    rows = {line.split()[0]: line.split()[1:] for line in r.stdout.splitlines()[1:] if line.strip()}
    assert set(rows) == {"deepmimic-walk", "ALL"}
    clips, infeasible, moment = rows["deepmimic-walk"]
    assert int(clips) == 1 and 0.0 < float(infeasible) < 1.0 and float(moment) > 0


def test_lookahead_continuation_prints_identical_motions_and_the_steps_saved():
    r = _run("lookahead_continuation.py", "--only", "bow", "--seconds", "1", "--set", "lookahead_horizon=0.4")
    assert r.returncode == 0, r.stderr[-2000:]
    row = next(line for line in r.stdout.splitlines() if line.startswith("ALL"))
    clips, identical, held, steps_new, steps_cont, ratio = row.split()[1:7]
    assert int(clips) == int(identical) == int(held) == 2
    assert int(steps_cont) < int(steps_new) and float(ratio) > 2
    bad = _run("lookahead_continuation.py", "--set", "lookahead_continue=1")
    assert bad.returncode != 0 and len(bad.stderr.strip().splitlines()) == 1


def test_the_skating_ratio_sees_the_robots_soles():
    """A robot standing on the floor and gliding forward at 1 m/s skates on every frame pair: its
    feet are measured at their soles (the H1's ankle origin, 7 cm above its sole, never passed the
    5 cm contact test and read 0 on every clip), one left and one right."""
    code = """
import numpy as np
from physmodpo_core import get_registry
from physmodpo_core.metrics import foot_skating_ratio
from track_real import _feet, _skating
for name in ("unitree-h1", "unitree-g1"):
    emb = get_registry().create("embodiment", name, {})
    q = np.repeat(emb.rest_qpos()[None], 31, axis=0)
    q[:, 0] += np.arange(31) / 30.0
    p = emb.qpos_to_motion(q, 30.0).positions
    feet = _feet(emb)
    names = [emb.skeleton.joint_names[j] for j in feet[0]]
    print(name, names[0].startswith("left_"), names[1].startswith("right_"), round(_skating(p, feet, 30.0), 2),
          round(foot_skating_ratio(p, 30.0, feet[0]), 2))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=BENCH, timeout=120,
                       env=dict(os.environ, OMP_NUM_THREADS="1"))
    assert r.returncode == 0, r.stderr[-2000:]
    rows = {line.split()[0]: line.split()[1:] for line in r.stdout.splitlines()}
    assert rows["unitree-h1"] == ["True", "True", "1.0", "0.0"]  # measured at the ankle it never skated
    assert rows["unitree-g1"][:3] == ["True", "True", "1.0"]


def test_masked_tracking_prints_both_references_and_refuses_an_unmasked_tracker():
    r = _run("masked_tracking.py", "--limit", "1", "--max-frames", "20", "--joints", "pelvis,cross",
             "--densities", "0.5")
    assert r.returncode == 0, r.stderr
    assert "from the clip: held" in r.stdout and "from standing: held" in r.stdout
    rows = [line.split() for line in r.stdout.splitlines() if line.startswith(("pelvis ", "cross "))]
    assert [row[0] for row in rows] == ["pelvis", "cross"] and all(len(row) == 9 for row in rows)
    bad = _run("masked_tracking.py", "--tracker", "mujoco-wbc", "--limit", "1")
    assert bad.returncode != 0 and "not a masked tracker" in bad.stderr
