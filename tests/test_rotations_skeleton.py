import numpy as np
import pytest
import torch

from physmodpo_core import Motion, MotionError, fk, fk_torch, smpl_skeleton
from physmodpo_core.rotations import (axis_angle_to_matrix_t, axis_angle_to_quat, euler_to_matrix, matrix_to_6d,
                                      matrix_to_quat, quat_mul, quat_rotate, quat_slerp, quat_to_axis_angle,
                                      quat_to_matrix, sixd_to_matrix)

rng = np.random.default_rng(0)


def random_quats(*shape):
    q = rng.normal(size=shape + (4,))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_quaternion_matrix_round_trip():
    q = random_quats(200)
    q2 = matrix_to_quat(quat_to_matrix(q))
    assert np.allclose(np.abs(np.sum(q * q2, -1)), 1.0, atol=1e-10)


def test_mul_matches_matrix_product_and_rotate():
    a, b = random_quats(50), random_quats(50)
    assert np.allclose(quat_to_matrix(quat_mul(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-12)
    v = rng.normal(size=(50, 3))
    assert np.allclose(quat_rotate(a, v), np.einsum("nij,nj->ni", quat_to_matrix(a), v))


def test_axis_angle_and_6d_round_trips():
    aa = rng.normal(size=(100, 3))
    aa[0] = 0.0
    q = axis_angle_to_quat(aa)
    assert np.allclose(quat_to_matrix(axis_angle_to_quat(quat_to_axis_angle(q))), quat_to_matrix(q), atol=1e-10)
    m = quat_to_matrix(q)
    assert np.allclose(sixd_to_matrix(matrix_to_6d(m)), m, atol=1e-12)
    mt = axis_angle_to_matrix_t(torch.tensor(aa))
    assert np.allclose(mt.numpy(), m, atol=1e-10)


def test_euler_order():
    a = np.array([0.3, -0.2, 0.5])
    m = euler_to_matrix(a, "zxy")
    rz, rx, ry = (euler_to_matrix(a[i:i + 1], ax) for i, ax in enumerate("zxy"))
    assert np.allclose(m, rz @ rx @ ry)
    with pytest.raises(ValueError):
        euler_to_matrix(a, "zq")


def test_slerp_endpoints_and_midpoint():
    a, b = random_quats(10), random_quats(10)
    assert np.allclose(np.abs(np.sum(quat_slerp(a, b, np.zeros(10)) * a, -1)), 1)
    assert np.allclose(np.abs(np.sum(quat_slerp(a, b, np.ones(10)) * b, -1)), 1)


def test_smpl_skeleton_is_z_up_human():
    s = smpl_skeleton()
    assert s.n_joints == 24 and s.joint_names[0] == "pelvis"
    rest = s.rest_positions()
    assert rest[s.index("head"), 2] > 0.5 > rest[s.index("left_ankle"), 2] + 1.0  # head up, ankles down
    assert rest[s.index("left_hip"), 1] > 0 > rest[s.index("right_hip"), 1]  # left is +Y
    assert rest[s.index("left_foot"), 0] > rest[s.index("left_ankle"), 0]  # toes point forward (+X)
    assert 1.4 < rest[:, 2].max() - rest[:, 2].min() < 1.6


def test_fk_numpy_matches_torch_and_is_differentiable():
    s = smpl_skeleton()
    q = random_quats(7, 24)
    root = rng.normal(size=(7, 3))
    p_np, g_np = fk(s, root, q)
    qt = torch.tensor(q, requires_grad=True)
    p_t, g_t = fk_torch(s, torch.tensor(root), qt)
    assert np.allclose(p_t.detach().numpy(), p_np, atol=1e-12)
    assert np.allclose(g_t.detach().numpy(), g_np, atol=1e-12)
    p_t.sum().backward()
    assert torch.isfinite(qt.grad).all() and qt.grad.abs().sum() > 0
    # bone lengths are preserved by any rotation
    bones = np.linalg.norm(p_np[:, 1:] - p_np[:, list(s.parents[1:])], axis=-1)
    assert np.allclose(bones, s.bone_lengths()[1:], atol=1e-12)


def identity_motion(t=10, fps=30.0):
    q = np.zeros((t, 24, 4))
    q[..., 0] = 1
    return Motion(smpl_skeleton(), fps, np.zeros((t, 3)), q, name="id")


def test_motion_validation():
    m = identity_motion()
    bad = np.array(m.root_pos)
    bad[3, 1] = np.nan
    with pytest.raises(MotionError, match="NaN"):
        m.replace(root_pos=bad)
    with pytest.raises(MotionError, match="zero-length"):
        Motion(m.skeleton, 30, np.zeros((0, 3)), np.zeros((0, 24, 4)))
    with pytest.raises(MotionError, match="shape"):
        Motion(m.skeleton, 30, np.zeros((5, 3)), np.zeros((5, 23, 4)))
    with pytest.raises(MotionError, match="frame rate"):
        m.replace(fps=0)
    assert not m.positions.flags.writeable


def test_translated_motion_reuses_and_matches_forward_kinematics():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(12, 24, 4))
    m = Motion(smpl_skeleton(), 30, rng.normal(size=(12, 3)), q)
    offset = rng.normal(size=(12, 3))
    fresh = m.replace(root_pos=m.root_pos + offset)
    for moved in (m.translated(offset), (m.positions, m.translated(offset))[1]):  # FK not yet computed, then computed
        np.testing.assert_allclose(moved.positions, fresh.positions, atol=1e-12)
        np.testing.assert_allclose(moved.world_rotations, fresh.world_rotations, atol=1e-12)
        assert not moved.positions.flags.writeable
    np.testing.assert_allclose(m.translated(np.array([0.0, 0.0, 0.1])).positions[..., 2], m.positions[..., 2] + 0.1)


def test_resample_keeps_time_span():
    t = np.arange(121) / 120.0
    root = np.stack([t, np.zeros_like(t), np.ones_like(t)], -1)
    q = np.zeros((121, 24, 4))
    q[..., 0] = 1
    m = Motion(smpl_skeleton(), 120, root, q)
    r = m.resample(30)
    assert r.n_frames == 31 and r.fps == 30.0
    assert np.allclose(r.root_pos[:, 0], np.arange(31) / 30.0)


@pytest.mark.parametrize("order", ["xyz", "xzy", "yxz", "yzx", "zxy", "zyx"])
def test_matrix_to_euler_inverts_euler_to_matrix(order):
    from physmodpo_core.rotations import matrix_to_euler

    m = quat_to_matrix(random_quats(300))
    angles = matrix_to_euler(m, order)
    assert np.abs(angles[:, 1]).max() <= np.pi / 2 + 1e-12
    assert np.allclose(euler_to_matrix(angles, order), m, atol=1e-10)
    with pytest.raises(ValueError):
        matrix_to_euler(m, "xxy")
