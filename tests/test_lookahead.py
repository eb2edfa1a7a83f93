"""Predictive sampling in the whole-body tracker (``lookahead_samples``): balance with lookahead.

The reactive controller loses a real walking clip (dataset-1 walk-right, happy) within 2 seconds:
the body drifts from the reference and falls. Rolling candidate target shifts forward in a copy of
the simulation lets it step and lean back. (The clip was walk-turn-right, normal, until the
swinging legs followed their feet rather than their captured angles, then walk-turn-left,
exhausted, until the SMPL legs' contacts with each other became soft: the reactive controller now
holds both; see ``tests/test_swing_legs.py``.)
"""

import numpy as np
import pytest

from physmodpo_core import get_registry
from physmodpo_plugins.trackers.mujoco_wbc import WBCParams


@pytest.fixture(scope="module")
def walk(embedded_clip):
    return embedded_clip("dataset-1_walk-right_happy_001", 60)


def _track(params: dict, motion, emb):
    return get_registry().create("tracker", "mujoco-wbc", params).track(motion, emb)


def test_bad_lookahead_params_are_refused():
    with pytest.raises(ValueError, match="lookahead"):
        WBCParams(lookahead_samples=-1)
    with pytest.raises(ValueError, match="lookahead"):
        WBCParams(lookahead_samples=4, lookahead_horizon=0.0)


def test_bad_accept_and_drift_are_refused():
    with pytest.raises(ValueError, match="lookahead_accept"):
        WBCParams(lookahead_accept=-0.01)
    with pytest.raises(ValueError, match="lookahead_drift"):
        WBCParams(lookahead_drift=float("nan"))


def _plannings(result, every: int = 3) -> int:
    """How many times the tracker replanned (every ``every`` control steps, from the first)."""
    return -(-result.info["control_steps"] // every)


def test_accepting_a_good_candidate_stops_sampling(smpl, walk):
    # tolerance 0: every replanning samples; the first candidate sampled is no shift
    short = walk.slice(0, 30)
    base = {"lookahead_samples": 6, "lookahead_horizon": 0.3, "lookahead_tolerance": 0.0}
    full = _track(base, short, smpl)
    assert full.info["lookahead_rollouts"] == 6 * _plannings(full)
    # no candidate costs less than a nanometre: the same plans, motion and rollouts
    same = _track({**base, "lookahead_accept": 1e-9}, short, smpl)
    np.testing.assert_array_equal(full.motion.root_pos, same.motion.root_pos)
    assert same.info["lookahead_rollouts"] == full.info["lookahead_rollouts"]
    # every candidate costs less than a metre: the kept plan and no shift are tried, no more
    quick = _track({**base, "lookahead_accept": 1.0}, short, smpl)
    assert quick.info["lookahead_rollouts"] == 2 * _plannings(quick)


def test_drift_keeps_a_plan_while_the_error_does_not_grow(smpl, walk):
    short = walk.slice(0, 20)
    reactive = _track({}, short, smpl)
    base = {"lookahead_samples": 6, "lookahead_horizon": 0.2, "lookahead_tolerance": 0.0}
    # no rollout is a metre worse than the body is now: the plan (no shift) is always kept
    kept = _track({**base, "lookahead_drift": 1.0}, short, smpl)
    np.testing.assert_array_equal(reactive.motion.root_pos, kept.motion.root_pos)
    assert kept.info["lookahead_rollouts"] == _plannings(kept)
    # a nanometre: a replanning whose rollout sees the error grow at all samples
    sampled = _track({**base, "lookahead_drift": 1e-9}, short, smpl)
    assert sampled.info["lookahead_rollouts"] > 3 * _plannings(sampled)


def test_one_sample_is_the_reactive_controller(smpl, walk):
    # a single candidate is the previous plan decayed from zero: always no shift
    short = walk.slice(0, 20)
    a = _track({}, short, smpl)
    b = _track({"lookahead_samples": 1, "lookahead_horizon": 0.2}, short, smpl)
    assert b.info["lookahead_rollouts"] > 0
    np.testing.assert_array_equal(a.motion.root_pos, b.motion.root_pos)


def test_lookahead_keeps_a_walk_the_reactive_controller_loses(smpl, walk):
    reactive = _track({}, walk, smpl)
    assert not reactive.success  # if this starts passing, pick a harder clip: the test must compare
    params = {"lookahead_samples": 8, "lookahead_every": 0.1, "lookahead_horizon": 0.8}  # the shorter, cheaper horizon
    planned = _track(params, walk, smpl)
    assert planned.success, planned.failure_reason
    assert float(np.mean(planned.diagnostics["body_pos_error"])) < 0.10


def test_lookahead_is_deterministic_for_a_seed(smpl, walk):
    params = {"lookahead_samples": 4, "lookahead_horizon": 0.3}
    short = walk.slice(0, 20)
    a, b = _track(params, short, smpl), _track(params, short, smpl)
    np.testing.assert_array_equal(a.motion.root_pos, b.motion.root_pos)
    assert a.info["lookahead_rollouts"] == b.info["lookahead_rollouts"] > 0


def test_reuse_keeps_a_predicted_plan_without_new_rollouts(smpl):
    """On a standing clip the kept plan's own rollout predicts it within tolerance: most replannings
    need no rollout, and the clip is tracked as well."""
    from physmodpo_core.data.dataset import load_default

    bow = next(m for m in load_default("test") if m.meta.get("content") == "bow").slice(0, 45)
    base = {"lookahead_samples": 4, "lookahead_horizon": 0.4}
    a = _track(base, bow, smpl)
    b = _track({**base, "lookahead_reuse": 0.2}, bow, smpl)
    assert a.success and b.success
    assert b.info["lookahead_reused"] > 0 and a.info["lookahead_reused"] == 0
    assert b.info["lookahead_rollouts"] < 0.6 * a.info["lookahead_rollouts"]
    err = [float(np.mean(r.diagnostics["body_pos_error"])) for r in (a, b)]
    assert err[1] < err[0] + 0.01


def test_pruned_rollouts_choose_the_same_plans(smpl, walk, monkeypatch):
    """A candidate whose costs so far already exceed the best plan's over the whole horizon is
    stopped early; the plans chosen, and so the tracked motion, are those of full rollouts."""
    from physmodpo_plugins.trackers import mujoco_wbc

    params = {"lookahead_samples": 6, "lookahead_horizon": 0.4}
    short = walk.slice(0, 24)
    pruned = _track(params, short, smpl)
    assert pruned.info["lookahead_pruned_steps"] > 0
    full_cost = mujoco_wbc._Lookahead.cost
    monkeypatch.setattr(mujoco_wbc._Lookahead, "cost", lambda self, data, t0, shift, bound=np.inf:
                        full_cost(self, data, t0, shift))
    full = _track(params, short, smpl)
    assert full.info["lookahead_pruned_steps"] == 0
    np.testing.assert_array_equal(pruned.motion.root_pos, full.motion.root_pos)
    assert pruned.info["lookahead_rollouts"] == full.info["lookahead_rollouts"]


def test_rollouts_step_at_their_own_physics_rate():
    """``lookahead_physics_hz`` sets the rollouts' physics steps per control step (rounded, at least
    one, at most the plant's); 0, the default, keeps the plant's rate, and a negative rate is refused."""
    assert WBCParams().rollout_substeps == 8  # the plant's 480 Hz under 60 Hz control
    assert WBCParams(lookahead_physics_hz=360).rollout_substeps == 6
    assert WBCParams(lookahead_physics_hz=2000).rollout_substeps == 8
    assert WBCParams(lookahead_physics_hz=100).rollout_substeps == 2
    assert WBCParams(lookahead_physics_hz=10).rollout_substeps == 1
    assert WBCParams(physics_hz=240, control_hz=120).rollout_substeps == 2
    with pytest.raises(ValueError, match="lookahead_physics_hz"):
        WBCParams(lookahead_physics_hz=-1)


def test_the_rollout_model_is_a_copy_at_the_rollout_rate(smpl, walk):
    """The rollouts step a copy of the plant's model at the rollout rate, made once; the plant's own
    model keeps its rate, and a track reports the rate its rollouts used."""
    params = {"lookahead_samples": 2, "lookahead_horizon": 0.1, "lookahead_physics_hz": 360}
    tr = get_registry().create("tracker", "mujoco-wbc", params)
    model, _, _ = tr._model(smpl)
    fast = tr._at_rate(model, 360)
    assert fast is not model and fast is tr._at_rate(model, 360) and tr._at_rate(model, 480) is model
    assert fast.opt.timestep == pytest.approx(1 / 360) and model.opt.timestep == pytest.approx(1 / 480)
    assert fast.nv == model.nv and np.array_equal(fast.body_mass, model.body_mass)
    r = tr.track(walk.slice(0, 10), smpl)
    assert r.info["lookahead_physics_hz"] == 360 and r.info["physics_hz"] == 480
    full = _track({**params, "lookahead_physics_hz": 0}, walk.slice(0, 10), smpl)
    assert full.info["lookahead_physics_hz"] == 480


def test_a_kept_plans_rollout_is_continued_not_redone(smpl):
    """While the kept plan's rollout predicted the body's present state, the next replanning continues
    that rollout by the steps since (the rest of it is the same), not a new one: the same plans
    and motion as rolling out anew, for a fraction of the simulated steps."""
    from physmodpo_core.data.dataset import load_default

    bow = next(m for m in load_default("test") if m.meta.get("content") == "bow").slice(0, 45)
    base = {"lookahead_samples": 4, "lookahead_horizon": 0.4}
    fresh = _track({**base, "lookahead_continue": 0.0}, bow, smpl)
    kept = _track(base, bow, smpl)
    assert fresh.success and kept.success
    np.testing.assert_array_equal(kept.motion.root_pos, fresh.motion.root_pos)
    assert kept.info["lookahead_rollouts"] == fresh.info["lookahead_rollouts"]
    assert fresh.info["lookahead_continued"] == 0 and kept.info["lookahead_continued"] > 0
    assert kept.info["lookahead_steps"] < 0.3 * fresh.info["lookahead_steps"]


def test_a_continued_rollout_costs_what_a_new_one_would(smpl, walk, monkeypatch):
    """Every continued rollout gives, step by step, the costs a new rollout from the body's state gives
    (rollout times are counted in control steps as the main loop counts them: a frame index rounded
    at a half frame would otherwise differ), also on a walk where plans are sampled and shifted."""
    import mujoco

    from physmodpo_plugins.trackers import mujoco_wbc

    checked = []
    continued = mujoco_wbc._Lookahead._continued

    def both(self, data, t, plan):
        cost = continued(self, data, t, plan)
        if cost is not None:
            kept = (self.last_steps, self.last_states, self.last_end, self.scratch, self.rollout_steps)
            self.scratch = mujoco.MjData(self.model)
            again = self.cost(data, t, plan)
            checked.append((cost, again, list(kept[0]), list(self.last_steps)))
            self.last_steps, self.last_states, self.last_end, self.scratch, self.rollout_steps = kept
        return cost

    monkeypatch.setattr(mujoco_wbc._Lookahead, "_continued", both)
    r = _track({"lookahead_samples": 4, "lookahead_horizon": 0.4}, walk.slice(0, 40), smpl)
    assert r.info["lookahead_continued"] == len(checked) > 5
    assert r.info["lookahead_rollouts"] > r.info["control_steps"] / 3 + 5  # some replannings sampled
    for cost, again, steps, new_steps in checked:
        assert cost == again and steps == new_steps


def test_rollouts_are_continued_only_where_they_predicted_the_body(smpl, walk):
    """Rollouts at another physics rate than the plant's do not predict its state to the tolerance, so
    each replanning rolls out anew; a negative tolerance is refused."""
    r = _track({"lookahead_samples": 2, "lookahead_horizon": 0.2, "lookahead_physics_hz": 360}, walk.slice(0, 20), smpl)
    assert r.info["lookahead_continued"] == 0 and r.info["lookahead_rollouts"] > 0
    loose = _track({"lookahead_samples": 2, "lookahead_horizon": 0.2, "lookahead_physics_hz": 360,
                    "lookahead_continue": 1.0}, walk.slice(0, 20), smpl)
    assert loose.info["lookahead_continued"] > 0
    with pytest.raises(ValueError, match="lookahead_continue"):
        WBCParams(lookahead_continue=-1e-3)
