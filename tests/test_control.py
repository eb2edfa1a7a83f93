"""Spatial-control conditions (physmodpo_core.control) from real clips."""

import numpy as np
import pytest

from physmodpo_core.control import (CONTROL_JOINTS, control_error, joint_indices, make_conditions, sample_mask,
                                    sample_training_mask)
from physmodpo_core.skeleton import SMPL_JOINTS
from physmodpo_core.testing.samples import real_motions

POOL = set(joint_indices(CONTROL_JOINTS))


@pytest.fixture(scope="module")
def clips():
    return real_motions(3, 60)


def test_cross_conditions_match_the_clips(clips):
    conds = make_conditions(clips, density=0.25, max_frames=50, seed=0)
    assert [c.id for c in conds] == [m.name for m in clips]
    for c, m in zip(conds, clips):
        assert c.n_frames == 50 and c.fps == 30.0
        assert c.text in m.meta["captions"]
        assert c.targets.shape == (50, 24, 3) and c.mask.shape == (50, 24)
        np.testing.assert_allclose(c.targets[c.mask], m.positions[:50][c.mask])
        joints = set(np.nonzero(c.mask.any(0))[0])
        assert joints and joints <= POOL, f"cross joints {joints} outside {POOL}"
        # every controlled joint is controlled on round(0.25 * 50) = 12 frames
        assert set(c.mask.sum(0)[sorted(joints)]) == {int(round(0.25 * 50))}
        assert control_error(m.slice(0, 50), c) < 1e-9


def test_density_and_named_joints(clips):
    for density in (0.02, 0.1, 0.5, 1.0):
        (c,) = make_conditions(clips[:1], density=density, joints=("pelvis", "left_wrist"), max_frames=60)
        assert set(np.nonzero(c.mask.any(0))[0]) == {0, SMPL_JOINTS.index("left_wrist")}
        assert c.mask[:, 0].sum() == max(1, round(density * 60))
    with pytest.raises(ValueError, match="unknown control joint 'wrist'"):
        make_conditions(clips[:1], joints=("wrist",))
    with pytest.raises(ValueError, match="density"):
        make_conditions(clips[:1], density=1.5)


def test_deterministic_per_seed_and_varied_across_seeds(clips):
    a = make_conditions(clips, seed=3)
    b = make_conditions(clips, seed=3)
    assert all(np.array_equal(x.mask, y.mask) and x.text == y.text for x, y in zip(a, b))
    masks = [tuple(map(bytes, (c.mask for c in make_conditions(clips, seed=s)))) for s in range(6)]
    assert len(set(masks)) == 6
    # across many draws the cross setting uses every joint of the pool, in subsets of several sizes
    rng = np.random.default_rng(0)
    sizes, used = set(), set()
    for _ in range(200):
        joints = np.nonzero(sample_mask(30, rng, density=0.1).any(0))[0]
        sizes.add(len(joints))
        used |= set(joints)
    assert used == POOL and sizes == set(range(1, len(CONTROL_JOINTS) + 1))


def test_text_only_conditions(clips):
    conds = make_conditions(clips, density=0.0, max_frames=40)
    assert all(c.targets is None and c.mask is None and not c.has_control and c.n_frames == 40 for c in conds)
    assert np.isnan(control_error(clips[0], conds[0]))


def test_training_masks_mix_text_only_and_cross():
    rng = np.random.default_rng(1)
    masks = [sample_training_mask(80, rng, p_none=0.25) for _ in range(400)]
    none = np.mean([not m.any() for m in masks])
    assert 0.18 < none < 0.32
    densities = [m[:, m.any(0)].mean() for m in masks if m.any()]
    assert min(densities) < 0.03 and max(densities) > 0.7  # from one keyframe up to (nearly) every frame
    assert not any(sample_training_mask(10, rng, p_none=0.0).any() == 0 for _ in range(20))
    assert not any(sample_training_mask(10, rng, p_none=1.0).any() for _ in range(20))
