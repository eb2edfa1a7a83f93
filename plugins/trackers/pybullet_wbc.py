"""``pybullet-wbc`` and ``pybullet-hover``: the same whole-body controller, with PyBullet as the simulator.

The plant is the embodiment's PyBullet model (``load_pybullet``), driven by joint torques
(``TORQUE_CONTROL``) within the torque limits; contacts and friction come from PyBullet.
The controller computes its dynamics on a MuJoCo copy of the same body, synchronised with
PyBullet's state at every control step, so a spec swaps the simulator and nothing else
(same params, same controller, same failure checks).

PyBullet has no implicit joint damping, and explicit damping on top of the controller made
the light links of the URDF (1 g between a joint's three hinges) unstable, so between
control steps the torque is simply held; without MuJoCo's low-level joint PD in between, the
controller runs at least at :data:`MIN_CONTROL_HZ` here (held for 1/60 s the body falls on
clips MuJoCo tracks). The rate used is in each result's ``info["control_hz"]``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from physmodpo_core import hookimpl

from .mujoco_wbc import MujocoWBC, WBCParams, _masked

__all__ = ["PyBulletWBC"]


class _PyBulletPlant:
    """PyBullet as the plant; MuJoCo data as the controller's synchronised view of it."""

    def __init__(self, embodiment, model, physics_hz: int):
        import pybullet as p

        self.p = p
        self.emb, self.model = embodiment, model
        self.client = p.connect(p.DIRECT)
        self.body = embodiment.load_pybullet(self.client)
        p.setTimeStep(1.0 / physics_hz, physicsClientId=self.client)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        self.joints = list(embodiment.pybullet_joint_indices(self.client, self.body))
        self.tau_max = np.asarray(embodiment.torque_limits, dtype=np.float64)

    def reset(self, data, qpos, qvel) -> None:
        self.emb.pybullet_set_qpos(self.client, self.body, qpos, qvel)

    def observe(self, data) -> None:
        q, v = self.emb.pybullet_get_state(self.client, self.body)
        data.qpos[:] = q
        data.qvel[:] = v

    def advance(self, data, ep, tau, qacc, n_sub: int) -> None:
        p = self.p
        force = np.clip(tau, -self.tau_max, self.tau_max).tolist()
        for _ in range(n_sub):  # applied torques are cleared by every step: send them again
            p.setJointMotorControlArray(self.body, self.joints, p.TORQUE_CONTROL, forces=force,
                                        physicsClientId=self.client)
            p.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if self.p.isConnected(self.client):
            self.p.disconnect(self.client)


#: the lowest controller rate in PyBullet (see the module docstring)
MIN_CONTROL_HZ = 120


class PyBulletWBC(MujocoWBC):
    """Whole-body tracker in PyBullet (see the module docstring)."""

    simulator = "pybullet"

    def __init__(self, params: WBCParams | None = None, name: str = "pybullet-wbc"):
        super().__init__(params, name)
        p = self.params
        if p.control_hz < MIN_CONTROL_HZ:
            rate = MIN_CONTROL_HZ if p.physics_hz % MIN_CONTROL_HZ == 0 else p.physics_hz
            self.params = replace(p, control_hz=rate)

    def _model(self, embodiment):
        model, kp, kd = super()._model(embodiment)
        # the controller's dynamics must be PyBullet's: its URDF bodies have no armature, joint
        # damping or friction loss
        model.dof_armature[:] = 0.0
        model.dof_damping[:] = 0.0
        model.dof_frictionloss[:] = 0.0
        return model, kp, kd

    def _plant(self, embodiment, model, kp, kd):
        return _PyBulletPlant(embodiment, model, self.params.physics_hz)


@hookimpl
def physmodpo_register_trackers(register):
    register("pybullet-wbc", factory=lambda p: PyBulletWBC(p, "pybullet-wbc"), params=WBCParams,
             summary="the mujoco-wbc whole-body controller with PyBullet as the simulator")
    register("pybullet-hover", factory=lambda p: PyBulletWBC(_masked(p), "pybullet-hover"), params=WBCParams,
             summary="masked whole-body tracking in PyBullet: follows only the controlled targets, keeps balance")
