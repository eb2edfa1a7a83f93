"""Evaluation metrics with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from physmodpo_core.evaluation import (ROW_KEYS, _distinct_caption_batches, control_errors, diversity,
                                       evaluate_tracked, fid, m2t_score, r_precision)
from physmodpo_core.metrics import foot_skating_ratio, jerk
from physmodpo_core.testing.samples import conditions_for, failed_result, real_motions
from physmodpo_core.types import Condition, TrackResult


# ---------------------------------------------------------------------------- R-precision

def test_identical_embeddings_give_perfect_retrieval():
    e = np.random.default_rng(0).normal(size=(70, 16))
    r = r_precision(e, e, [f"caption {i}" for i in range(70)], batch_size=32)
    assert r == {"R@1": 1.0, "R@2": 1.0, "R@3": 1.0, "MM-Dist": 0.0}


def test_r_precision_hand_computed():
    t = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]])
    m = np.array([[1.0, 0.0],     # own text 0 is the nearest: rank 0
                  [3.0, 0.0],     # distances 3, 7 (own), 10.4, 12.2: rank 1
                  [9.0, 9.0],     # text 3 nearer (1.4), text 1 tied with own text 2 (9.06): rank 1
                  [0.0, 1.0]])    # own text 3 is the farthest (13.5): rank 3
    r = r_precision(m, t, ["a", "b", "c", "d"], batch_size=32)
    assert r["R@1"] == 0.25 and r["R@2"] == 0.75 and r["R@3"] == 0.75
    own = [1.0, 7.0, math.hypot(9, 1), math.hypot(10, 9)]
    assert abs(r["MM-Dist"] - np.mean(own)) < 1e-12


def test_batches_hold_distinct_captions_and_the_batch_size():
    texts = ["walk"] * 5 + ["run"] * 3 + [f"x{i}" for i in range(12)]
    batches = _distinct_caption_batches(texts, 6, seed=1)
    assert sorted(i for b in batches for i in b) == list(range(20))
    for b in batches:
        assert len(b) <= 6 and len({texts[i] for i in b}) == len(b)
    # five "walk" items need five batches
    assert len(batches) >= 5
    assert _distinct_caption_batches(texts, 6, seed=1) == batches


def test_r_precision_is_computed_per_batch():
    # 4 pairs, batch size 2: within a batch the two texts are far apart, across batches they are close,
    # so each motion is right in its own batch although the global nearest text is wrong
    t = np.array([[0.0, 0.0], [0.1, 0.0], [100.0, 0.0], [100.1, 0.0]])
    m = t + np.array([[0.09, 0.0], [0.0, 0.0], [0.09, 0.0], [0.0, 0.0]])
    texts = ["a", "b", "c", "d"]
    one = r_precision(m, t, texts, batch_size=4)
    assert one["R@1"] == 0.5  # motions 0 and 2 sit nearer to the neighbouring text
    r1 = [r_precision(m, t, texts, batch_size=2, seed=s)["R@1"] for s in range(20)]
    assert max(r1) == 1.0 and min(r1) >= 0.5  # when (0, 2) land together with (1, 3): perfect


def test_r_precision_rejects_bad_input():
    e = np.zeros((3, 4))
    with pytest.raises(ValueError, match="match"):
        r_precision(e, e, ["a", "b"])
    with pytest.raises(ValueError, match="distinct"):
        r_precision(e, e, ["a", "a", "a"])
    with pytest.raises(ValueError, match="NaN"):
        r_precision(np.full((3, 4), np.nan), e, ["a", "b", "c"])


# ---------------------------------------------------------------------------- FID, diversity, M2T

def test_fid_known_answers():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 6)) + 0.5
    assert abs(fid(a, a)) < 1e-8
    c = np.array([1.0, -2.0, 0.0, 0.5, 0.0, 3.0])
    assert abs(fid(a, a + c) - c @ c) < 1e-8  # a shift moves only the means
    mu, s = a.mean(0), np.cov(a, rowvar=False)
    # doubling: mu -> 2 mu, S -> 4 S: ||mu||^2 + tr S + 4 tr S - 2 tr(2 S) = ||mu||^2 + tr S
    assert abs(fid(a, 2 * a) - (mu @ mu + np.trace(s))) < 1e-6


def test_fid_with_fewer_samples_than_dimensions_is_finite():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(10, 64)), rng.normal(size=(12, 64))
    v = fid(a, b)
    assert np.isfinite(v) and v > 0
    assert abs(fid(a, a)) < 1e-6
    with pytest.raises(ValueError, match="at least 2"):
        fid(a[:1], b)
    with pytest.raises(ValueError, match="widths"):
        fid(a, b[:, :3])


def test_diversity_known_answers():
    e = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert diversity(e, pairs=300, seed=0) == 5.0  # every pair is the two distinct points
    same = np.ones((10, 3))
    assert diversity(same, pairs=50) == 0.0
    e = np.random.default_rng(0).normal(size=(40, 4))
    assert diversity(e, seed=1) == diversity(e, seed=1) != diversity(e, seed=2)
    with pytest.raises(ValueError, match="at least 2"):
        diversity(e[:1])


def test_m2t_score_maps_cosine_to_unit_interval():
    e = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert m2t_score(e, e) == 1.0
    assert m2t_score(e, -e) == 0.0
    assert m2t_score(e, e[::-1]) == 0.5
    assert abs(m2t_score(np.array([[1.0, 1.0]]), np.array([[1.0, 0.0]])) - (np.sqrt(0.5) + 1) / 2) < 1e-12


# ---------------------------------------------------------------------------- control errors

def _control_condition(m, entries):
    """entries: list of (frame, joint, offset vector) added to the motion's own position."""
    p = m.positions
    targets = np.zeros_like(p)
    mask = np.zeros(p.shape[:2], bool)
    for f, j, off in entries:
        mask[f, j] = True
        targets[f, j] = p[f, j] + np.asarray(off, float)
    return Condition(text="x", n_frames=m.n_frames, targets=targets, mask=mask)


def test_control_errors_hand_computed():
    a, b = real_motions()[:2]
    ca = _control_condition(a, [(i * 5, 0, [0.1, 0.0, 0.0]) for i in range(5)] + [(40, 20, [0.0, 0.6, 0.0])])
    cb = _control_condition(b, [(i, 0, [0.0, 0.0, 0.1]) for i in range(10)])
    plain = Condition(text="x", n_frames=a.n_frames)
    out = control_errors([a, b, a], [ca, cb, plain])
    err_a, err_b = (5 * 0.1 + 0.6) / 6, 0.1
    assert abs(out["Err"] - (err_a + err_b) / 2) < 1e-9
    assert out["Traj err 0.2"] == 0.5 and out["Traj err 0.5"] == 0.5
    assert abs(out["Loc err 0.5"] - (1 / 6 + 0) / 2) < 1e-12
    nan = control_errors([a], [plain])
    assert all(math.isnan(v) for v in nan.values())


def test_control_errors_hold_the_last_frame_of_a_short_track():
    a = real_motions()[0]
    c = _control_condition(a, [(50, 0, [0.0, 0.0, 0.0])])
    short = a.slice(0, 10)
    expected = np.linalg.norm(short.positions[-1, 0] - a.positions[50, 0])
    assert abs(control_errors([short], [c])["Err"] - expected) < 1e-12


# ---------------------------------------------------------------------------- one row

class _LookupJudge:
    """A fixed encoder for known answers: motion name -> vector, caption -> vector."""

    def __init__(self, motion_vecs, text_vecs):
        self.m, self.t = motion_vecs, text_vecs

    def encode_motions(self, motions):
        return np.stack([self.m[x.name] for x in motions])

    def encode_texts(self, texts):
        return np.stack([self.t[x] for x in texts])


def test_row_of_perfect_tracks_of_real_motions():
    motions = list(real_motions())
    conds = conditions_for(motions)
    vecs = np.eye(3) * 2.0
    judge = _LookupJudge({m.name: v for m, v in zip(motions, vecs)}, {c.text: v for c, v in zip(conds, vecs)})
    results = [TrackResult(reference=m, motion=m, success=True) for m in motions]
    row = evaluate_tracked(results, conds, judge, vecs, batch_size=32, diversity_pairs=100)
    assert tuple(row) == ROW_KEYS
    assert row["N"] == 3 and abs(row["FID"]) < 1e-6
    assert row["R@1"] == 1.0 and row["MM-Dist"] == 0.0 and row["M2T"] == 1.0
    assert abs(row["Diversity"] - 2.0 * np.sqrt(2)) < 1e-12  # all pairs of distinct rows of 2*I
    assert abs(row["Jerk"] - np.mean([jerk(m.positions, m.fps) for m in motions])) < 1e-9
    feet = [motions[0].skeleton.index("left_foot"), motions[0].skeleton.index("right_foot")]
    assert abs(row["Skating"] - np.mean([foot_skating_ratio(m.positions, m.fps, feet) for m in motions])) < 1e-12
    assert row["success"] == 1.0 and row["tracker_success"] == 1.0 and row["track_error"] == 0.0
    assert math.isnan(row["Err"])  # no control in these prompts


def test_row_counts_failed_tracks_on_what_was_simulated():
    motions = list(real_motions())
    conds = conditions_for(motions)
    vecs = np.eye(3)
    judge = _LookupJudge({m.name: v for m, v in zip(motions, vecs)}, {c.text: v for c, v in zip(conds, vecs)})
    shifted = motions[1].replace(root_pos=motions[1].root_pos + [0.0, 0.0, 0.6])  # 0.6 m off: above threshold
    results = [TrackResult(reference=motions[0], motion=motions[0], success=True),
               TrackResult(reference=motions[1], motion=shifted, success=True),
               failed_result(motions[2])]
    row = evaluate_tracked(results, conds, judge, vecs, success_threshold=0.5)
    assert row["tracker_success"] == pytest.approx(2 / 3)
    assert row["success"] == pytest.approx(1 / 3)  # the 0.6 m track exceeds the 0.5 m threshold
    assert row["track_error"] == pytest.approx(100 * 0.6 / 3)  # cm; the failed track's 10 frames are exact
    assert row["Jerk"] == pytest.approx(np.mean([jerk(r.motion.positions, 30.0) for r in results]))


def test_row_with_a_single_prompt_has_nan_for_set_metrics():
    m = real_motions()[0]
    c = conditions_for([m])
    judge = _LookupJudge({m.name: np.array([1.0, 0.0])}, {c[0].text: np.array([0.0, 1.0])})
    row = evaluate_tracked([TrackResult(reference=m, motion=m, success=True)], c, judge, np.eye(2))
    assert math.isnan(row["FID"]) and math.isnan(row["R@1"]) and math.isnan(row["Diversity"])
    assert row["M2T"] == 0.5 and abs(row["MM-Dist"] - np.sqrt(2)) < 1e-12
    with pytest.raises(ValueError, match="conditions"):
        evaluate_tracked([TrackResult(reference=m, motion=m, success=True)], [], judge, np.eye(2))
