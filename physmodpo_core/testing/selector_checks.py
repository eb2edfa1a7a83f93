"""Pair-selector contract checks."""

from __future__ import annotations

from ..types import RewardScores
from . import check
from .samples import conditions_for, real_motions


def _candidates():
    motions = list(real_motions())
    cond = conditions_for(motions)[0]
    # three candidates: the first dominates on both rewards, the last is dominated
    scores = [RewardScores({"a": -0.1, "b": -0.1}), RewardScores({"a": -0.5, "b": -0.2}),
              RewardScores({"a": -0.9, "b": -0.8})]
    return cond, motions, scores


@check("selector")
def check_pair_is_valid(plugin, info):
    cond, motions, scores = _candidates()
    pair = plugin.select(cond, motions, scores, [True, True, True])
    assert pair is not None, "a clearly dominating candidate gave no pair"
    w = next(i for i, m in enumerate(motions) if m is pair.winner)
    lo = next(i for i, m in enumerate(motions) if m is pair.loser)
    assert w != lo, "winner and loser are the same candidate"
    assert all(scores[w][k] >= scores[lo][k] for k in scores[w].names()), "the winner is worse on some reward"


@check("selector")
def check_failed_track_never_wins(plugin, info):
    cond, motions, scores = _candidates()
    pair = plugin.select(cond, motions, scores, [False, True, True])
    assert pair is None or pair.winner is not motions[0], "a failed track was chosen as the winner"


@check("selector")
def check_deterministic(plugin, info):
    cond, motions, scores = _candidates()
    a = plugin.select(cond, motions, scores, [True] * 3)
    b = plugin.select(cond, motions, scores, [True] * 3)
    assert (a is None) == (b is None) and (a is None or (a.winner is b.winner and a.loser is b.loser))


@check("selector")
def check_identical_scores_give_no_pair(plugin, info):
    cond, motions, _ = _candidates()
    same = [RewardScores({"a": -0.3, "b": -0.3})] * 3
    assert plugin.select(cond, motions, same, [True] * 3) is None, "identical candidates produced a pair"


@check("selector")
def check_meta_names_the_candidates(plugin, info):
    cond, motions, scores = _candidates()
    pair = plugin.select(cond, motions, scores, [True] * 3)
    assert pair is not None, "a clearly dominating candidate gave no pair"
    w, lo = pair.meta.get("winner"), pair.meta.get("loser")
    assert isinstance(w, int) and isinstance(lo, int), f"pair.meta must hold int winner/loser indices, got {pair.meta}"
    assert motions[w] is pair.winner and motions[lo] is pair.loser, "meta indices do not point at winner and loser"
    assert pair.winner_scores is scores[w] and pair.loser_scores is scores[lo], "pair scores are not the candidates'"


@check("selector")
def check_all_failed_gives_no_pair(plugin, info):
    cond, motions, scores = _candidates()
    assert plugin.select(cond, motions, scores, [False] * 3) is None, "a pair was built although every track failed"
