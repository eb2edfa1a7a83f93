"""The dominance and fuse pair selectors."""

from __future__ import annotations

import numpy as np
import pytest

from physmodpo_core.params import SpecError, validate_params
from physmodpo_core.registry import get_registry
from physmodpo_core.testing.samples import conditions_for, real_motions
from physmodpo_core.types import Condition, RewardScores
from physmodpo_plugins.selectors import DominanceParams, FuseParams, fused_scores
from physmodpo_plugins.selectors.dominance import DominanceSelector
from physmodpo_plugins.selectors.fuse import FuseSelector


def _cands(k: int):
    base = list(real_motions())
    # distinct objects so that identity tells candidates apart
    return [base[i % len(base)].replace(name=f"cand{i}") for i in range(k)]


def _scores(rows, names=("track", "slide", "m2t")):
    return [RewardScores(dict(zip(names, r))) for r in rows]


COND = Condition(text="a person walks", n_frames=60)


def _idx(pair):
    return pair.meta["winner"], pair.meta["loser"]


def test_dominance_keeps_the_largest_fused_gap_among_dominating_pairs():
    c = _cands(4)
    s = _scores([(-0.10, -0.10, 0.5),
                 (-0.20, -0.20, 0.6),   # best m2t, so nothing dominates it and it dominates nothing with m2t <
                 (-0.30, -0.30, 0.1),   # dominated by 0 (and by 1)
                 (-0.15, -0.05, 0.3)])  # not comparable with 0
    pair = DominanceSelector().select(COND, c, s, [True] * 4)
    assert pair is not None and _idx(pair) in {(0, 2), (1, 2), (3, 2)}
    # fused (min-max per reward over the 4): check the chosen gap is the largest among the valid ones
    r = np.array([[x["track"], x["slide"], x["m2t"]] for x in s])
    f = fused_scores(r, ("track", "slide", "m2t"), [0, 1, 2], {}, "minmax")
    valid = [(w, lo) for w in range(4) for lo in range(4) if w != lo and np.all(r[w] > r[lo])]
    best = max(valid, key=lambda p: f[p[0]] - f[p[1]])
    assert _idx(pair) == best and abs(pair.gap - (f[best[0]] - f[best[1]])) < 1e-12
    assert pair.winner is c[best[0]] and pair.loser is c[best[1]]
    assert pair.meta["rewards"] == ["track", "slide", "m2t"] and pair.meta["n_valid"] == len(valid)


def test_dominance_is_strict_and_no_dominating_pair_gives_none():
    c = _cands(3)
    s = _scores([(-0.1, -0.2, 0.5), (-0.2, -0.1, 0.5), (-0.3, -0.3, 0.7)])  # everyone best on something
    assert DominanceSelector().select(COND, c, s, [True] * 3) is None
    # a tie on one reward (and not on every candidate) blocks strict dominance
    s = _scores([(-0.1, -0.1, 0.5), (-0.2, -0.1, 0.4)] + [(-0.1, 0.0, 0.9)])
    p = DominanceSelector().select(COND, c, s, [True] * 3)
    assert p is not None and _idx(p) == (2, 1)


def test_dominance_margins_and_switching_a_reward_off():
    c = _cands(2)
    s = _scores([(-0.10, -0.1, 0.50), (-0.12, -0.2, 0.60)])  # 0 better on track and slide, worse on m2t
    assert DominanceSelector().select(COND, c, s, [True, True]) is None
    off = DominanceSelector(DominanceParams(margins={"m2t": -1e9}))
    p = off.select(COND, c, s, [True, True])
    assert p is not None and _idx(p) == (0, 1)
    # a margin larger than the track difference (0.02) removes the pair again
    strict = DominanceSelector(DominanceParams(margins={"m2t": -1e9, "track": 0.05}))
    assert strict.select(COND, c, s, [True, True]) is None


def test_dominance_threshold_on_the_fused_gap():
    c = _cands(3)
    s = _scores([(-0.10, -0.10, 0.50), (-0.11, -0.11, 0.49), (-0.5, -0.5, 0.1)])
    p = DominanceSelector().select(COND, c, s, [True] * 3)
    assert _idx(p) == (0, 2) and abs(p.gap - 1.0) < 1e-12  # min-max: best = 1, worst = 0 on every reward
    assert DominanceSelector(DominanceParams(threshold=1.0)).select(COND, c, s, [True] * 3) is None


def test_failed_candidates_never_win_but_may_lose():
    c = _cands(3)
    s = _scores([(-0.1, 0.0, 0.9), (-0.2, -0.1, 0.5), (-1.0, -1.0, -1.0)])
    p = DominanceSelector().select(COND, c, s, [False, True, False])
    assert p is not None and _idx(p) == (1, 2) and p.meta["loser_success"] is False
    p = FuseSelector().select(COND, c, s, [False, True, False])
    assert p is not None and _idx(p) == (1, 2)


def test_control_reward_counts_only_with_spatial_control():
    c = _cands(2)
    names = ("track", "slide", "m2t", "control")
    s = _scores([(-0.1, -0.1, 0.6, 0.0), (-0.2, -0.2, 0.5, 0.0)], names)
    p = DominanceSelector().select(COND, c, s, [True, True])
    assert p is not None and p.meta["rewards"] == ["track", "slide", "m2t"]
    mask = np.zeros((60, 24), bool)
    mask[::10, 0] = True
    ctrl = Condition(text="x", n_frames=60, targets=np.zeros((60, 24, 3)), mask=mask)
    # with control, equal control scores are constant and skipped, a worse one blocks the pair
    s2 = _scores([(-0.1, -0.1, 0.6, -0.3), (-0.2, -0.2, 0.5, -0.1)], names)
    assert DominanceSelector().select(ctrl, c, s2, [True, True]) is None
    assert DominanceSelector().select(COND, c, s2, [True, True]) is not None


def test_constant_rewards_are_skipped_unless_asked():
    c = _cands(2)
    s = _scores([(-0.1, 0.0, 0.6), (-0.2, 0.0, 0.5)])  # no foot slides in either
    assert DominanceSelector().select(COND, c, s, [True, True]) is not None
    assert DominanceSelector(DominanceParams(skip_constant=False)).select(COND, c, s, [True, True]) is None
    # constant over the successful candidates counts, although a failed one holds -1
    c3 = _cands(3)
    s3 = _scores([(-0.1, 0.0, 0.6), (-0.2, 0.0, 0.5), (-1.0, -1.0, -1.0)])
    p = DominanceSelector(DominanceParams(threshold=0.0)).select(COND, c3, s3, [True, True, False])
    assert p is not None and p.meta["rewards"] == ["track", "m2t"] and p.meta["n_valid"] == 3


def test_fuse_is_best_versus_worst_of_the_weighted_sum():
    c = _cands(3)
    s = _scores([(-0.1, -0.5, 0.5), (-0.3, 0.0, 0.6), (-0.2, -0.2, 0.1)])
    # min-max per reward: track [1, 0, .5], slide [0, 1, .6], m2t [.8, 1, 0]
    f = np.array([1 + 0 + 0.8, 0 + 1 + 1, 0.5 + 0.6 + 0]) / 3
    p = FuseSelector().select(COND, c, s, [True] * 3)
    assert _idx(p) == (1, 2) and np.allclose(p.meta["fused"], f) and abs(p.gap - (f[1] - f[2])) < 1e-12
    # a heavier weight on track makes candidate 0 the winner and 1 the loser: [3.8, 2, 2.1] / 5
    p = FuseSelector(FuseParams(weights={"track": 3.0})).select(COND, c, s, [True] * 3)
    assert _idx(p) == (0, 1) and abs(p.gap - 1.8 / 5) < 1e-12
    # fuse does not need dominance: the winner is worse than the loser on slide
    assert s[0]["slide"] < s[1]["slide"]


def test_unknown_reward_names_in_params_are_errors():
    c = _cands(2)
    s = _scores([(-0.1, -0.1, 0.6), (-0.2, -0.2, 0.5)])
    with pytest.raises(ValueError, match="trak"):
        DominanceSelector(DominanceParams(margins={"trak": 0.1})).select(COND, c, s, [True, True])
    with pytest.raises(ValueError, match="rewards"):
        DominanceSelector().select(COND, c, [s[0], RewardScores({"track": 0.0})], [True, True])
    with pytest.raises(ValueError, match="must match"):
        DominanceSelector().select(COND, c, s, [True])


def test_params_come_from_yaml_mappings():
    p = validate_params(DominanceParams, {"margins": {"track": 0.001, "slide": -1e9}, "weights": {"m2t": 2},
                                          "threshold": 0.05, "normalize": "zscore"}, plugin="dominance")
    assert p.margins == {"track": 0.001, "slide": -1e9} and p.weights == {"m2t": 2.0} and p.normalize == "zscore"
    with pytest.raises(SpecError, match="normalize"):
        validate_params(DominanceParams, {"normalize": "rank"}, plugin="dominance")
    with pytest.raises(SpecError, match="weight"):
        validate_params(FuseParams, {"weights": {"track": -1}}, plugin="fuse")
    reg = get_registry()
    assert {"dominance", "fuse"} <= set(reg.names("selector"))
    sel = reg.create("selector", "dominance", {"threshold": 0.1})
    assert sel.params.threshold == 0.1


def test_zscore_normalisation_gives_the_same_dominance_winner_here():
    c = _cands(3)
    s = _scores([(-0.10, -0.10, 0.50), (-0.11, -0.11, 0.49), (-0.5, -0.5, 0.1)])
    p = DominanceSelector(DominanceParams(normalize="zscore")).select(COND, c, s, [True] * 3)
    assert _idx(p) == (0, 2)


def test_single_candidate_or_none_successful_gives_no_pair():
    c = _cands(2)
    s = _scores([(-0.1, -0.1, 0.6), (-0.2, -0.2, 0.5)])
    for sel in (DominanceSelector(), FuseSelector()):
        assert sel.select(COND, c[:1], s[:1], [True]) is None
        assert sel.select(COND, c, s, [False, False]) is None
    conds = conditions_for(real_motions())
    assert DominanceSelector().select(conds[0], c, s, [True, True]) is not None
