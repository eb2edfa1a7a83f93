"""Real sample inputs for the contract checks: short clips of the embedded motion capture."""

from __future__ import annotations

from functools import lru_cache

from ..types import Condition, Motion, TrackResult


@lru_cache(maxsize=4)
def real_motions(n: int = 3, frames: int = 60) -> tuple[Motion, ...]:
    """``n`` real SMPL motions (distinct content labels where possible), ``frames`` long, 30 fps."""
    from ..data.dataset import load_default

    clips = load_default(split="test")
    chosen, seen = [], set()
    for m in sorted(clips, key=lambda c: c.name):
        label = m.meta.get("content")
        if m.n_frames >= frames and label not in seen:
            chosen.append(m.slice(0, frames))
            seen.add(label)
        if len(chosen) == n:
            break
    if len(chosen) < n:
        raise RuntimeError(f"the embedded dataset has fewer than {n} test clips of {frames} frames")
    return tuple(chosen)


def conditions_for(motions) -> list[Condition]:
    return [Condition(text=str(m.meta.get("captions", [m.name])[0]), n_frames=m.n_frames, fps=m.fps, id=m.name)
            for m in motions]


def identity_results(motions) -> list[TrackResult]:
    """Results as if a perfect tracker had realised each motion unchanged (checks only)."""
    return [TrackResult(reference=m, motion=m, success=True, info={"tracker": "identity"}) for m in motions]


def failed_result(motion: Motion) -> TrackResult:
    """A track that fell at frame 10."""
    return TrackResult(reference=motion, motion=motion.slice(0, 10), success=False, failure_reason="fall",
                       failure_frame=10)
