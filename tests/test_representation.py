import numpy as np
import torch

from physmodpo_core import Motion, smpl_skeleton
from physmodpo_core.representation import FEATURE_DIM, LAYOUT, Normalizer, decode, encode, positions_t


def walking_motion(t=45):
    rng = np.random.default_rng(1)
    aa = 0.3 * rng.normal(size=(t, 24, 3))
    from physmodpo_core.rotations import axis_angle_to_quat

    root = np.stack([np.linspace(0, 1.2, t), np.zeros(t), np.full(t, 0.95)], -1)
    return Motion(smpl_skeleton(), 30, root, axis_angle_to_quat(aa), name="w")


def test_encode_decode_round_trip():
    m = walking_motion()
    f = encode(m)
    assert f.shape == (m.n_frames, FEATURE_DIM) and f.dtype == np.float32
    back = decode(f)
    assert np.abs(back.positions - m.positions).max() < 1e-4
    rel = f[:, LAYOUT["positions"]].reshape(-1, 24, 3)
    assert np.allclose(rel[:, 0, :2], 0, atol=1e-6)


def test_positions_t_matches_decode():
    m = walking_motion()
    f = torch.tensor(encode(m), dtype=torch.float64, requires_grad=True)
    p = positions_t(f)
    assert np.abs(p.detach().numpy() - m.positions).max() < 1e-4
    p[:, 20].sum().backward()
    assert torch.isfinite(f.grad).all()


def test_normalizer():
    f = encode(walking_motion())
    n = Normalizer.fit([f, f])
    z = n.normalize(f)
    assert np.allclose(n.denormalize(z), f, atol=1e-5)
    assert np.all(n.std >= 1e-2)
