"""``pybullet-wbc`` and ``pybullet-hover``: the same whole-body controller, with PyBullet as the simulator.

The plant is the embodiment's PyBullet model (``load_pybullet``), driven by joint torques
(``TORQUE_CONTROL``) within the torque limits; contacts and friction come from PyBullet.
The controller computes its dynamics on a MuJoCo copy of the same body, synchronised with
PyBullet's state at every control step, so a spec swaps the simulator and nothing else
(same params, same controller, same failure checks).

PyBullet has no joint armature either. On the SMPL body's distal links rotors stand in for it
(``SMPLParams.pybullet_rotors``: the toes' and hands' inertia raised by the armature, 0.02 kg m^2, see
``plugins/embodiments/_urdf_builder.py``), and the controller's MuJoCo copy has the same rotors and
no armature, so its dynamics are PyBullet's. Without them those hinges were 50 to 500 times lighter
than in MuJoCo, and the tracker held 41% of the test clips and no walk (45% of the training clips);
with them 48% and 57%, and 12 of the 41 training walks (MuJoCo: 70% and 75%).

PyBullet has no implicit joint damping, and explicit damping on top of the controller made
the light links of the URDF (1 g between a joint's three hinges) unstable. Between control
steps each joint therefore gets the controller's torque (within ``1 - pb_motor_share`` of its
limit) plus a PyBullet velocity motor towards the joint velocity the controller predicted,
whose force is capped at ``pb_motor_share`` of the limit: a bounded damper that the
constraint solver applies implicitly, the counterpart of MuJoCo's implicit low-level PD, and
with it the total stays within the torque limit. (Only bodies built from such compound joints,
the SMPL humanoid, get the motors: the robots' single hinges track better without them.) With
the torque held alone the toes and ankles (0.2 to 1.4 kg) rang up to PyBullet's 100 rad/s cap
within a few steps on about half of the standing clips (any deep self-intersection of the start
pose did it at once). The controller runs at least at :data:`MIN_CONTROL_HZ` here (held for
1/60 s the body falls on clips MuJoCo tracks). The rate used is in each result's
``info["control_hz"]``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from physmodpo_core import hookimpl

from .mujoco_wbc import MujocoWBC, WBCParams, _masked, prepare_model

__all__ = ["PyBulletWBC", "PyBulletWBCParams"]


@dataclass(frozen=True)
class PyBulletWBCParams(WBCParams):
    """:class:`WBCParams` with PyBullet's own default swing-foot gain.

    At MuJoCo's 15 rad/s, PyBullet's contact impulses between the SMPL legs' overlapping capsules
    tipped guide_feminine_001 over within 4 frames (and the test clips' success fell from 0.41 to
    0.39); at 10 rad/s it stands. Since the legs pass through each other in PyBullet
    (``SMPLParams.pybullet_leg_contacts``), 15 rad/s held 26 of the test clips reactively and
    10 rad/s 25 (at 10 solver iterations), so it stays 10. Everything else is shared, so a spec still
    swaps the simulator alone.
    """

    foot_freq: float = 10.0


class _PyBulletPlant:
    """PyBullet as the plant; MuJoCo data as the controller's synchronised view of it."""

    def __init__(self, embodiment, model, physics_hz: int, motor_share: float, solver_iterations: int):
        # (motor_share and solver_iterations: the params pb_motor_share and pb_solver_iterations)
        import pybullet as p

        self.p = p
        self.emb, self.model = embodiment, model
        self.client = p.connect(p.DIRECT)
        self.body = embodiment.load_pybullet(self.client)
        p.setTimeStep(1.0 / physics_hz, physicsClientId=self.client)
        p.setGravity(0, 0, -9.81, physicsClientId=self.client)
        p.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), physicsClientId=self.client)
        self.joints = list(embodiment.pybullet_joint_indices(self.client, self.body))
        self.tau_max = np.asarray(embodiment.torque_limits, dtype=np.float64)
        # the motors go on every joint of a body built from compound joints (a light link between
        # the hinges); the robots' single hinges track better without them (G1: 0.50 against 0.36
        # reactive success on the test clips; H1: 0.39 against 0.32)
        masses = np.array([p.getDynamicsInfo(self.body, j, physicsClientId=self.client)[0] for j in self.joints])
        self.motor_share = motor_share if bool((masses < LIGHT_LINK_MASS).any()) else 0.0
        self.motor_force = (self.motor_share * self.tau_max).tolist()
        self.tau_cap = (1.0 - self.motor_share) * self.tau_max
        self.physics_seconds = 0.0  # wall time inside PyBullet's stepSimulation

    def reset(self, data, qpos, qvel) -> None:
        self.emb.pybullet_set_qpos(self.client, self.body, qpos, qvel)

    def begin(self, data) -> None:
        """Synchronises the controller's MuJoCo view with PyBullet's state and brings it up to date."""
        import mujoco

        q, v = self.emb.pybullet_get_state(self.client, self.body)
        data.qpos[:] = q
        data.qvel[:] = v
        mujoco.mj_forward(self.model, data)

    def advance(self, data, ep, tau, qacc, n_sub: int) -> None:
        p = self.p
        force = np.clip(tau, -self.tau_cap, self.tau_cap).tolist()
        if self.motor_share > 0:
            # the joint velocities the controller predicts at the end of each physics step
            d, h = ep.ctrl.act_dof, self.model.opt.timestep
            v_pred = (data.qvel[d] + qacc[d] * (h * np.arange(1, n_sub + 1))[:, None]).tolist()
        for k in range(n_sub):  # applied torques are cleared by every step: send them again
            if self.motor_share > 0:
                p.setJointMotorControlArray(self.body, self.joints, p.VELOCITY_CONTROL,
                                            targetVelocities=v_pred[k], forces=self.motor_force,
                                            physicsClientId=self.client)
            p.setJointMotorControlArray(self.body, self.joints, p.TORQUE_CONTROL, forces=force,
                                        physicsClientId=self.client)
            t0 = time.perf_counter()
            p.stepSimulation(physicsClientId=self.client)
            self.physics_seconds += time.perf_counter() - t0

    def close(self) -> None:
        if self.p.isConnected(self.client):
            self.p.disconnect(self.client)


#: a PyBullet link lighter than this (kg) sits between the hinges of a compound joint
LIGHT_LINK_MASS = 0.05

#: the lowest controller rate in PyBullet (see the module docstring)
MIN_CONTROL_HZ = 120


class PyBulletWBC(MujocoWBC):
    """Whole-body tracker in PyBullet (see the module docstring)."""

    simulator = "pybullet"

    def __init__(self, params: WBCParams | None = None, name: str = "pybullet-wbc"):
        super().__init__(params or PyBulletWBCParams(), name)
        self._rollout_models: dict[int, tuple] = {}
        p = self.params
        if p.control_hz < MIN_CONTROL_HZ:
            rate = MIN_CONTROL_HZ if p.physics_hz % MIN_CONTROL_HZ == 0 else p.physics_hz
            self.params = replace(p, control_hz=rate)

    def _build_model(self, embodiment):
        model, kp, kd = super()._build_model(embodiment)
        # the controller's dynamics must be PyBullet's: its URDF bodies have no armature, joint
        # damping or friction loss, but may have rotors in the armature's place; a rotor turns with
        # the link of its hinge, so it is that link's inertia (the same about every axis: it adds to
        # the principal moments), which makes the two bodies' inertia agree
        model.dof_armature[:] = 0.0
        for hinge, inertia in getattr(embodiment, "pybullet_rotor_inertias", {}).items():
            model.body_inertia[model.jnt_bodyid[model.joint(hinge).id]] += inertia
        model.dof_damping[:] = 0.0
        model.dof_frictionloss[:] = 0.0
        return model, kp, kd

    def _rollout_model(self, embodiment, model):
        """The lookahead's rollouts keep the embodiment's own MuJoCo model (its armature included):
        without armature, MuJoCo's stiff low-level PD on the light SMPL links diverged within 0.1 s
        of a rollout, and every plan looked like a fall."""
        key = id(embodiment)
        if key not in self._rollout_models:
            self._rollout_models[key] = (embodiment, prepare_model(embodiment, self.params)[0])
        return self._rollout_models[key][1]

    def _plant(self, embodiment, model, kp, kd):
        return _PyBulletPlant(embodiment, model, self.params.physics_hz, self.params.pb_motor_share,
                              self.params.pb_solver_iterations)


@hookimpl
def physmodpo_register_trackers(register):
    register("pybullet-wbc", factory=lambda p: PyBulletWBC(p, "pybullet-wbc"), params=PyBulletWBCParams,
             summary="the mujoco-wbc whole-body controller with PyBullet as the simulator")
    register("pybullet-hover", factory=lambda p: PyBulletWBC(_masked(p), "pybullet-hover"), params=PyBulletWBCParams,
             summary="masked whole-body tracking in PyBullet: follows only the controlled targets, keeps balance")
