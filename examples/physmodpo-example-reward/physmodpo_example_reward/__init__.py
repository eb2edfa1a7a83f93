"""Example third-party physmodpo plugin: the ``upright`` reward."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from physmodpo_core import hookimpl


@dataclass(frozen=True)
class UprightParams:
    """Params of the upright reward."""

    top_joint: str = "neck"  #: the joint whose direction from the root defines the torso axis
    worst: float = -1.0  #: score of a failed track


class UprightReward:
    """Mean over frames of cos(angle between root->top_joint and world +Z); 1 is fully upright."""

    name = "upright"

    def __init__(self, params: UprightParams) -> None:
        self.params = params
        self.worst = float(params.worst)

    def score(self, results, conditions) -> np.ndarray:
        out = np.empty(len(results))
        for i, r in enumerate(results):
            if not r.success:
                out[i] = self.worst
                continue
            pos = r.motion.positions
            top = r.motion.skeleton.index(self.params.top_joint)
            axis = pos[:, top] - pos[:, 0]
            cos = axis[:, 2] / np.maximum(np.linalg.norm(axis, axis=-1), 1e-9)
            out[i] = float(np.mean(cos))
        return out


@hookimpl
def physmodpo_register_rewards(register):
    register("upright", factory=UprightReward, params=UprightParams,
             summary="torso uprightness of the tracked motion (example third-party plugin)")
