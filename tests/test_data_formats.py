"""DeepMimic and AMASS importers."""

from __future__ import annotations

import numpy as np
import pytest

from physmodpo_core.data.amass import motion_from_smpl_params, read_amass
from physmodpo_core.rotations import quat_to_matrix
from physmodpo_core.skeleton import SMPL_TO_WORLD, smpl_skeleton
from physmodpo_core.types import MotionError


def _smpl_native_fk(poses, trans):
    """Reference FK in SMPL's own axes (x left, y up, z forward), model-origin translation."""
    from physmodpo_core.rotations import axis_angle_to_quat

    sk = smpl_skeleton()
    native = sk.offsets @ SMPL_TO_WORLD
    t = poses.shape[0]
    aa = np.zeros((t, 24, 3))
    nb = 24 if poses.shape[1] == 72 else 22
    aa[:, :nb] = poses[:, :nb * 3].reshape(t, nb, 3)
    r = quat_to_matrix(axis_angle_to_quat(aa))
    g = [r[:, 0]]
    p = [trans + np.einsum("tij,j->ti", r[:, 0], native[0])]
    for j in range(1, 24):
        q = sk.parents[j]
        g.append(g[q] @ r[:, j])
        p.append(p[q] + np.einsum("tij,j->ti", g[q], native[j]))
    return np.stack(p, 1)


@pytest.mark.parametrize("width", [72, 156])
def test_amass_round_trip_z_up(tmp_path, width):
    rng = np.random.default_rng(1)
    t = 24
    poses = rng.normal(0, 0.3, (t, width))
    trans = rng.normal(0, 0.5, (t, 3))
    path = tmp_path / "clip_poses.npz"
    np.savez(path, poses=poses, trans=trans, mocap_framerate=np.array(60.0), betas=np.zeros(16))
    m = read_amass(path, fps=None, ground=False)
    assert m.fps == 60.0 and m.n_frames == t
    ref = _smpl_native_fk(poses, trans)  # in a Z-up AMASS world the native FK *is* world positions
    np.testing.assert_allclose(m.positions, ref, atol=1e-9)
    if width == 156:
        np.testing.assert_allclose(m.rotations[:, 22:], np.tile([1.0, 0, 0, 0], (t, 2, 1)), atol=1e-12)
    m30 = read_amass(path)  # resampled, on the ground
    assert m30.fps == 30.0 and m30.n_frames == 12
    assert "ground_shift_m" in m30.meta


def test_amass_y_up_turns_to_z_up():
    poses = np.zeros((2, 72))
    m = motion_from_smpl_params(poses, np.zeros((2, 3)), 30.0, up="y")
    sk = smpl_skeleton()
    np.testing.assert_allclose(m.positions[0] - m.positions[0, 0], sk.rest_positions(), atol=1e-12)
    assert m.positions[0, 15, 2] > m.positions[0, 7, 2]  # head above ankle: Z is up


def test_amass_errors(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, poses=np.zeros((3, 70)), trans=np.zeros((3, 3)), mocap_framerate=30.0)
    with pytest.raises(MotionError, match="bad.npz"):
        read_amass(p)
    q = tmp_path / "nokey.npz"
    np.savez(q, poses=np.zeros((3, 72)))
    with pytest.raises(MotionError, match="trans"):
        read_amass(q)


def test_deepmimic_one_clip():
    from physmodpo_core.data.deepmimic import import_deepmimic, pybullet_motion_files, read_deepmimic

    files = pybullet_motion_files()
    if not files:
        pytest.skip("pybullet_data ships no humanoid3d clips")
    walk = [f for f in files if f.stem == "humanoid3d_walk"][0]
    names, pos, fps = read_deepmimic(walk)
    assert pos.shape[1] == len(names) and fps > 0
    # legs keep their length over the clip (rigid FK)
    i, k = names.index("right_hip"), names.index("right_knee")
    thigh = np.linalg.norm(pos[:, i] - pos[:, k], axis=-1)
    np.testing.assert_allclose(thigh, 1.686184 * 0.25, rtol=1e-6)
    (m, rep), = import_deepmimic([walk], iters=40)
    assert m.fps == 30.0 and rep.mean_error < 0.04
    assert m.meta["content"] == "walk" and m.meta["captions"]


def test_deepmimic_bad_file(tmp_path):
    from physmodpo_core.data.deepmimic import read_deepmimic

    p = tmp_path / "humanoid3d_x.txt"
    p.write_text('{"Frames": [[0.03, 1, 2]]}')
    with pytest.raises(MotionError, match="humanoid3d_x.txt"):
        read_deepmimic(p)
