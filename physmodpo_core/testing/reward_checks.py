"""Reward contract checks."""

from __future__ import annotations

import numpy as np

from . import check
from .samples import conditions_for, failed_result, identity_results, real_motions


def _batch():
    motions = real_motions()
    return identity_results(motions), conditions_for(motions)


@check("reward")
def check_scores_shape_and_finite(plugin, info):
    results, conds = _batch()
    s = np.asarray(plugin.score(results, conds))
    assert s.shape == (len(results),), f"score() returned shape {s.shape}, expected ({len(results)},)"
    assert np.all(np.isfinite(s)), f"non-finite scores {s}"


@check("reward")
def check_deterministic(plugin, info):
    results, conds = _batch()
    a = np.asarray(plugin.score(results, conds))
    b = np.asarray(plugin.score(results, conds))
    assert np.array_equal(a, b), f"two calls gave {a} and {b}"


@check("reward")
def check_batch_order_independent(plugin, info):
    results, conds = _batch()
    a = np.asarray(plugin.score(results, conds))
    b = np.asarray(plugin.score(results[::-1], conds[::-1]))[::-1]
    assert np.allclose(a, b, rtol=1e-6, atol=1e-9), f"scores depend on batch order: {a} vs {b}"


@check("reward")
def check_failed_track_gets_worst(plugin, info):
    results, conds = _batch()
    worst = float(plugin.worst)
    assert np.isfinite(worst), "worst must be finite so that selectors can compare it"
    s = np.asarray(plugin.score([failed_result(results[0].reference)] + results, [conds[0]] + conds))
    assert s[0] == worst, f"a failed track scored {s[0]}, expected worst={worst}"
    assert np.all(s[1:] >= worst), f"a successful track scored below worst: {s[1:]} < {worst}"


@check("reward")
def check_failed_only_and_empty_batches(plugin, info):
    results, conds = _batch()
    s = np.asarray(plugin.score([failed_result(results[0].reference)], [conds[0]]))
    assert s.shape == (1,) and s[0] == float(plugin.worst), f"a batch of one failed track scored {s}"
    e = np.asarray(plugin.score([], []))
    assert e.shape == (0,), f"an empty batch gave shape {e.shape}, expected (0,)"
