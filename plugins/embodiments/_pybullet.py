"""The PyBullet side of an embodiment, shared by the SMPL humanoid and the robots.

An embodiment that loads itself into PyBullet records a layout per (client, body) in
``self._pb_layouts`` (joint indices in MuJoCo's qpos order, link indices, the floor); this
mixin turns that into MuJoCo-layout state access.
"""

from __future__ import annotations

import numpy as np


class PyBulletAccess:
    """``pybullet_*`` helpers over ``self._pb_layouts`` (filled by the embodiment's ``load_pybullet``)."""

    _pb_layouts: dict

    def _layout(self, client: int, body: int):
        try:
            return self._pb_layouts[(client, body)]
        except KeyError:
            raise KeyError(f"body {body} of client {client} was not loaded by this embodiment's load_pybullet") from None

    def pybullet_joint_indices(self, client: int, body: int) -> tuple[int, ...]:
        """PyBullet joint index of each hinge, in :attr:`joint_names` (MuJoCo qpos[7:]) order."""
        return self._layout(client, body).joint_indices

    def pybullet_floor(self, client: int, body: int) -> int:
        """Body id of the floor plane added by ``load_pybullet`` (-1 if none)."""
        return self._layout(client, body).floor

    def pybullet_set_qpos(self, client: int, body: int, qpos, qvel=None) -> None:
        """Put the PyBullet body in MuJoCo state ``qpos`` (nq,) [and ``qvel`` (nv,)]."""
        from ._urdf_builder import set_qpos

        set_qpos(client, body, self._layout(client, body), qpos, qvel)

    def pybullet_get_state(self, client: int, body: int) -> tuple[np.ndarray, np.ndarray]:
        """The PyBullet body's state as MuJoCo ``(qpos (nq,), qvel (nv,))``."""
        from ._urdf_builder import get_state

        return get_state(client, body, self._layout(client, body))

    def pybullet_body_positions(self, client: int, body: int) -> np.ndarray:
        """World positions (J, 3) of the body frames, in skeleton joint order (= ``Motion.positions``)."""
        from ._urdf_builder import link_frames

        return link_frames(client, body, self._layout(client, body))[0]
