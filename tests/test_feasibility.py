"""reference_wrench_residual: zero for a body standing on its feet, the whole weight for one in the air."""

import numpy as np

from physmodpo_core import get_registry
from physmodpo_plugins.trackers.mujoco_wbc import WBCParams, reference_wrench_residual


def _standing(n=20):
    emb = get_registry().create("embodiment", "smpl", {})
    return emb, emb.qpos_to_motion(np.tile(emb.rest_qpos(), (n, 1)), 30.0)


def test_standing_still_is_feasible():
    emb, m = _standing()
    r = reference_wrench_residual(emb, m)
    assert r.shape == (m.n_frames, 2)
    assert r[:, 0].max() < 0.02 and r[:, 1].max() < 0.01


def test_a_hovering_body_needs_its_whole_weight():
    emb, m = _standing()
    lifted = m.replace(root_pos=m.root_pos + np.array([0.0, 0.0, 0.3]))
    r = reference_wrench_residual(emb, lifted, WBCParams())
    np.testing.assert_allclose(r[:, 0], 1.0, atol=0.02)  # no foot planted: gravity is unmatched


def test_a_body_sliding_sideways_faster_and_faster_is_infeasible():
    emb, m = _standing(30)
    t = np.arange(m.n_frames) / 30.0
    # 1.5 g sideways: more than the friction cone (mu 0.7) can give
    shift = np.c_[0.5 * 1.5 * 9.81 * t ** 2, np.zeros_like(t), np.zeros_like(t)]
    r = reference_wrench_residual(emb, m.replace(root_pos=m.root_pos + shift), WBCParams(contact_speed=100.0))
    assert np.median(r[5:-5, 0]) > 0.3
