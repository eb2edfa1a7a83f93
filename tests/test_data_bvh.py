"""BVH parsing, joint maps and SMPL retargeting."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from physmodpo_core.data.bvh import parse_bvh, read_bvh
from physmodpo_core.data.joint_maps import BANDAI, CMU, bvh_targets, get_joint_map, load_joint_map, map_positions
from physmodpo_core.data.retarget import resample_positions, retarget_many
from physmodpo_core.feet import lowest_sole
from physmodpo_core.types import MotionError

from data_helpers import MAX_NAMES, MB_NAMES, SMALL_BVH, synth_bvh


def test_small_bvh_fk_and_channel_order():
    b = parse_bvh(SMALL_BVH, "small.bvh")
    assert b.joint_names == ("Hips", "Leg", "Leg_End")
    assert b.parents == (-1, 0, 1)
    assert b.n_frames == 2 and b.fps == 2.0
    pos, rot = b.fk()
    np.testing.assert_allclose(pos[0], [[1, 2, 3], [1, -8, 3], [1, -13, 3]], atol=1e-9)
    # frame 1: hips yaw 90 (about y), leg Xrotation 90 -> leg bone (0,-10,0) stays, end rotates
    np.testing.assert_allclose(pos[1, 1], [1, -8, 3], atol=1e-9)
    # end offset (0,-5,0): Rx(90) -> (0,0,-5); then Ry(90) of the hips -> (-5,0,0)
    np.testing.assert_allclose(pos[1, 2], [1 - 5, -8, 3], atol=1e-9)


@pytest.mark.parametrize("mutate,needle", [
    (lambda s: s.replace("  }\n}\nMOTION", "  }\nMOTION"), "unbalanced"),
    (lambda s: s.replace("    OFFSET 0 -10 0\n", ""), "no OFFSET"),
    (lambda s: s.replace("    CHANNELS 3 Xrotation Zrotation Yrotation\n", ""), "no CHANNELS"),
    (lambda s: s.replace("JOINT Leg", "BONE Leg"), "unknown keyword"),
    (lambda s: s.replace("Frames: 2", "Frames: 3"), "header says 3 frames"),
    (lambda s: s.replace("1 2 3 90 0 0 90 0 0", "1 2 3 90 0 0 90 0"), "has 8 values"),
    (lambda s: s.replace("1 2 3 90 0 0 90 0 0", "1 2 3 nan 0 0 90 0 0"), "NaN"),
    (lambda s: s.split("Frames")[0] + "Frames: 0\nFrame Time: 0.5\n", "zero frames"),
    (lambda s: s.replace("Xrotation Zrotation Yrotation", "Xrotation Zrotation Wrotation"), "unknown channel"),
])
def test_bvh_errors_name_file(tmp_path, mutate, needle):
    p = tmp_path / "bad.bvh"
    p.write_text(mutate(SMALL_BVH))
    with pytest.raises(MotionError) as e:
        read_bvh(p)
    assert str(p) in str(e.value) and needle in str(e.value)


@pytest.mark.parametrize("names", [MB_NAMES, MAX_NAMES], ids=["motionbuilder", "3dsmax"])
def test_cmu_namings_retarget_exactly(tmp_path, names):
    text, _ = synth_bvh(names, n_frames=41, fps=120.0)
    p = tmp_path / "cmu_clip.bvh"
    p.write_text(text)
    clip = bvh_targets(p, "cmu")
    assert clip["fps"] == 120.0
    (motion, rep), = retarget_many([clip], iters=60)
    assert motion.fps == 30.0 and motion.n_frames == 11  # 120 -> 30 fps: 40/4 + 1
    assert abs(rep.scale - 1.0) < 0.02  # same proportions, CMU units
    assert rep.mean_error < 0.01, rep
    # feet on the ground: the lowest sole corner touches z = 0
    lowest = lowest_sole(motion.skeleton, motion.positions, motion.world_rotations).min()
    assert abs(lowest) < 1e-6


def test_missing_joint_is_named(tmp_path):
    names = dict(MB_NAMES, left_knee="LeftKneeX")
    text, _ = synth_bvh(names, n_frames=3)
    p = tmp_path / "odd.bvh"
    p.write_text(text)
    with pytest.raises(MotionError) as e:
        bvh_targets(p, "cmu")
    assert str(p) in str(e.value) and "LeftLeg" in str(e.value)


def test_yaml_joint_map(tmp_path):
    custom = {k: f"J_{k}" for k in MB_NAMES}
    text, _ = synth_bvh(custom, n_frames=9, fps=30.0, unit=0.01)
    p = tmp_path / "custom.bvh"
    p.write_text(text)
    y = tmp_path / "MAP.yaml"
    body = "\n".join(f"  {k}: J_{k}" for k in MB_NAMES if k not in ("left_hand", "right_hand"))
    y.write_text(f"name: custom\nunit: 0.01\nup: y\nforward: auto\njoints:\n{body}\nweights:\n  spine1: 0.5\n")
    jm = get_joint_map(str(y))
    assert jm.unit == 0.01 and jm.weight("spine1") == 0.5
    (motion, rep), = retarget_many([bvh_targets(p, jm)], iters=60)
    assert rep.mean_error < 0.01
    bad = tmp_path / "BAD.yaml"
    bad.write_text("joints: {pelvis: Hips, elbow_thing: X}\n")
    with pytest.raises(MotionError, match="BAD.yaml"):
        load_joint_map(bad)


def test_forward_axis_and_y_up():
    # a Y-up source facing +Z must come out facing +X with Z up
    names = ["L", "R", "K", "A", "RK", "RA"]
    pos = np.array([[[0.1, 1.0, 0.0], [-0.1, 1.0, 0.0], [0.1, 0.5, 0.0], [0.1, 0.1, 0.0],
                     [-0.1, 0.5, 0.0], [-0.1, 0.1, 0.0]]])
    from physmodpo_core.data.joint_maps import JointMap
    jm = JointMap("t", {"left_hip": "L", "right_hip": "R", "left_knee": "K", "left_ankle": "A",
                        "right_knee": "RK", "right_ankle": "RA"}, unit=1.0, up="y")
    tg, w, d = map_positions(jm, names, pos, "t")
    np.testing.assert_allclose(tg[0, 1], [0.0, 0.1, 1.0], atol=1e-12)  # left hip -> +Y (left), up -> Z
    jm2 = JointMap("t2", jm.joints, unit=1.0, up="y", forward="+z")
    tg2, _, _ = map_positions(jm2, names, pos, "t")
    np.testing.assert_allclose(tg2, tg, atol=1e-12)


def test_resample_positions_120_to_30():
    x = np.arange(121, dtype=float)[:, None]
    y = resample_positions(x, 120.0, 30.0)
    assert y.shape == (31, 1)
    np.testing.assert_allclose(y[:, 0], np.arange(31) * 4.0)


def _bandai_dir():
    for d in (Path("/tmp/bn/bandai-namco-1"), Path("/tmp/physmodpo_bandai/bandai-namco-1")):
        if (d / "data").exists():
            return d
    return None


@pytest.mark.skipif(not Path("/work/shared").exists() or _bandai_dir() is None,
                    reason="Bandai-Namco source not available")
def test_real_bandai_clip():
    f = sorted((_bandai_dir() / "data").glob("dataset-1_walk_normal_*.bvh"))[0]
    b = read_bvh(f)
    assert len(b.joint_names) == 27 and b.fps == 30.0
    clip = bvh_targets(f, BANDAI)
    (m, rep), = retarget_many([clip], iters=80)
    assert rep.mean_error < 0.04
    assert m.n_frames == b.n_frames


def test_builtin_maps_validate():
    assert CMU.resolve(list(MB_NAMES.values()), "x")["left_shoulder"] == "LeftArm"
    assert CMU.resolve(list(MAX_NAMES.values()), "x")["left_shoulder"] == "LeftShoulder"
    with pytest.raises(MotionError, match="not an SMPL joint"):
        from physmodpo_core.data.joint_maps import JointMap
        JointMap("x", {"hips": "Hips"})
