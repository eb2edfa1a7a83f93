"""The five plugin kinds, as structural protocols.

A plugin never has to inherit from these classes: conformance is established
by the contract checks in :mod:`physmodpo_core.testing`, not by ``isinstance``.
Each protocol's docstrings are its API documentation.
"""

from __future__ import annotations

from typing import Any, Mapping, Protocol, Sequence, runtime_checkable

import numpy as np

from .skeleton import Skeleton
from .types import Condition, Motion, PreferencePair, RewardScores, TrackResult

__all__ = ["KINDS", "Embodiment", "Generator", "Tracker", "Reward", "PairSelector"]

#: The plugin kinds, in the order specs list their slots.
KINDS = ("embodiment", "generator", "tracker", "reward", "selector")


@runtime_checkable
class Embodiment(Protocol):
    """A simulated body: its kinematic tree, its physical model and its named parts.

    Attributes:
        name: the registry key (``"smpl"``, ``"unitree-g1"`` ...).
        skeleton: the kinematic tree that this embodiment's motions use.
        joint_names: the actuated degrees of freedom, in actuator order.
        feet: body names that may touch the floor during normal locomotion.
        end_effectors: body names of hands, feet and head.
        keypoints: SMPL joint name -> this embodiment's body name, for the joints
            that rewards, metrics and retargeting read.
        total_mass: kg.
    """

    name: str
    skeleton: Skeleton
    joint_names: tuple[str, ...]
    feet: tuple[str, ...]
    end_effectors: tuple[str, ...]
    keypoints: Mapping[str, str]
    total_mass: float

    def mjcf(self) -> str:
        """Return the MuJoCo MJCF XML of the body standing on a floor plane."""

    def load_pybullet(self, client: int) -> int:
        """Load the equivalent model into the PyBullet physics client ``client``; return its body id."""

    def motion_to_qpos(self, motion: Motion) -> np.ndarray:
        """Map a motion on :attr:`skeleton` to MuJoCo generalised positions (T, nq)."""

    def qpos_to_motion(self, qpos: np.ndarray, fps: float) -> Motion:
        """Inverse of :meth:`motion_to_qpos`: generalised positions (T, nq) to a motion."""

    def retarget(self, motion: Motion) -> Motion:
        """Turn an SMPL-skeleton motion into one on :attr:`skeleton` (identity for ``smpl``)."""


@runtime_checkable
class Generator(Protocol):
    """A conditional motion generator (the G of the paper).

    Attributes:
        name: the registry key.
        skeleton: the skeleton of the motions it produces.
        fps: frame rate of its output.
    """

    name: str
    skeleton: Skeleton
    fps: float

    def sample(self, conditions: Sequence[Condition], k: int, seed: int) -> list[list[Motion]]:
        """Draw ``k`` candidate motions for each condition.

        Returns one list of ``k`` motions per condition, each ``condition.n_frames``
        long at :attr:`fps`. The same seed gives the same motions.
        """

    def denoising_error(self, motions: Sequence[Motion], conditions: Sequence[Condition],
                        timesteps: Any, noise: Any, *, reference: bool = False) -> Any:
        """Per-sample denoising error e(x) (a torch tensor of shape (B,)) for DPO and SFT.

        ``timesteps`` and ``noise`` are shared between the winner and loser of a pair;
        ``reference=True`` evaluates the frozen reference copy instead of the trained model.
        """

    def trainable_parameters(self, selection: str = "all") -> list[Any]:
        """The torch parameters to fine-tune; ``selection`` names a group (``"all"``, ``"head"``...)."""

    def draw_noise(self, motions: Sequence[Motion], conditions: Sequence[Condition], seed: int) -> tuple[Any, Any]:
        """Draw ``(timesteps, noise)`` for a training batch, shaped for :meth:`denoising_error`.

        The same seed gives the same draw; the DPO trainer calls it once per pair
        batch and passes the result to both the winner's and the loser's error.
        """

    def sft_error(self, motions: Sequence[Motion], conditions: Sequence[Condition],
                  timesteps: Any, noise: Any) -> Any:
        """Per-sample supervised loss (B,) on ``motions`` (the winners) for the SFT term.

        For an x0-predicting diffusion model this is :meth:`denoising_error`; an
        autoregressive model may use its own training loss (Two-Forward).
        """

    def snapshot_reference(self) -> None:
        """Freeze a copy of the current weights as the DPO reference model."""

    def set_training(self, mode: bool) -> None:
        """Switch dropout and similar layers between training and sampling behaviour."""

    def save(self, path: str) -> None:
        """Write the current weights (safetensors) and their config atomically to ``path``."""

    def load(self, path: str) -> None:
        """Load weights written by :meth:`save`."""


@runtime_checkable
class Tracker(Protocol):
    """The physics operator T: realises a kinematic reference in simulation.

    The body is moved by joint torques within the embodiment's limits; any
    assist is off by default and its impulse is reported in the result.
    """

    name: str

    def track(self, reference: Motion, embodiment: Embodiment, *, condition: Condition | None = None,
              seed: int = 0) -> TrackResult:
        """Track ``reference`` on ``embodiment`` and return the realised motion.

        With ``condition`` holding a mask, a masked tracker follows only the
        controlled targets. Never raises for a bad motion: failures come back as a
        result with ``success=False`` and a reason.
        """


@runtime_checkable
class Reward(Protocol):
    """A score of a tracked motion; higher is better.

    Attributes:
        name: the registry key, also the key in :class:`RewardScores`.
        worst: the score a failed track receives.
    """

    name: str
    worst: float

    def score(self, results: Sequence[TrackResult], conditions: Sequence[Condition]) -> np.ndarray:
        """Score each tracked result against its condition; returns shape (N,)."""


@runtime_checkable
class PairSelector(Protocol):
    """Builds at most one preference pair from the K candidates of one condition."""

    name: str

    def select(self, condition: Condition, candidates: Sequence[Motion],
               scores: Sequence[RewardScores], success: Sequence[bool]) -> PreferencePair | None:
        """Return the chosen (winner, loser) pair, or None when no pair qualifies.

        A candidate whose track failed is never the winner.
        """
