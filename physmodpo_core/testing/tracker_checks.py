"""Tracker contract checks, run on the SMPL embodiment with short real clips."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import check
from .samples import real_motions

#: frames of each clip the checks track (1 s at 30 fps)
FRAMES = 30


@lru_cache(maxsize=1)
def _smpl():
    from ..registry import get_registry

    return get_registry().create("embodiment", "smpl", {})


def _clip():
    return real_motions(1, FRAMES)[0]


def _standing(n: int = FRAMES):
    emb = _smpl()
    return emb.qpos_to_motion(np.tile(emb.rest_qpos(), (n, 1)), 30.0).replace(name="standing")


def _results_equal(a, b) -> bool:
    return (a.success == b.success and a.failure_reason == b.failure_reason
            and a.motion.n_frames == b.motion.n_frames
            and np.array_equal(a.motion.root_pos, b.motion.root_pos)
            and np.array_equal(a.motion.rotations, b.motion.rotations))


@check("tracker")
def check_result_shapes_and_units(plugin, info):
    """The result holds the reference, a realised motion on the same skeleton and frame rate, finite values."""
    ref = _clip()
    r = plugin.track(ref, _smpl())
    assert r.reference is ref, "the result must carry the reference it was given"
    assert r.motion.skeleton.same_as(ref.skeleton), "the realised motion is on another skeleton"
    assert r.motion.fps == ref.fps, f"realised motion at {r.motion.fps} fps, reference at {ref.fps}"
    assert 1 <= r.motion.n_frames <= ref.n_frames
    if r.success:
        assert r.motion.n_frames == ref.n_frames, "a successful track must cover every reference frame"
    assert np.all(np.isfinite(r.motion.positions)), "non-finite realised positions"
    for k, v in r.diagnostics.items():
        assert np.shape(v)[:1] == (r.motion.n_frames,), f"diagnostic {k!r} has {np.shape(v)[:1]} rows"
    assert "body_pos_error" in r.diagnostics, "diagnostics must include body_pos_error (m)"


@check("tracker")
def check_deterministic(plugin, info):
    """The same reference and seed give the same realised motion."""
    ref = _clip()
    assert _results_equal(plugin.track(ref, _smpl(), seed=3), plugin.track(ref, _smpl(), seed=3))


@check("tracker")
def check_no_assist_by_default(plugin, info):
    """With default params the body is moved by joint torques alone."""
    r = plugin.track(_clip(), _smpl())
    assert r.assist_impulse == 0.0, f"default params apply a non-physical assist ({r.assist_impulse} N s)"


@check("tracker")
def check_holds_a_standing_pose(plugin, info):
    """Standing still in the rest pose for a second succeeds with a small error."""
    from ..types import Condition

    ref = _standing()
    cond = None
    if getattr(getattr(plugin, "params", None), "masked", False):
        mask = np.zeros((ref.n_frames, ref.skeleton.n_joints), bool)
        mask[:, ref.skeleton.index("pelvis")] = True
        cond = Condition("stand still", ref.n_frames, ref.fps, ref.positions, mask, id="standing")
    r = plugin.track(ref, _smpl(), condition=cond)
    assert r.success, f"standing failed: {r.failure_reason}"
    err = float(np.mean(r.diagnostics["body_pos_error"]))
    assert err < 0.03, f"mean body error {err * 100:.1f} cm while standing"


@check("tracker")
def check_implausible_motion_fails_without_raising(plugin, info):
    """A body floating 1 m above the floor is not tracked; the tracker returns a failure with a reason."""
    ref = _standing()
    lifted = ref.replace(root_pos=ref.root_pos + np.array([0.0, 0.0, 1.0]), name="floating")
    r = plugin.track(lifted, _smpl())
    assert not r.success and r.failure_reason, "a floating body was tracked successfully"
    assert r.failure_frame >= 0
