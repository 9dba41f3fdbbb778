"""The SO100's joints and position servos as the scripted experts command them.

:class:`ArmServos` holds the scene's addresses of the six joints (five arm joints and the
gripper, in :data:`evla_sim.sim.so100.JOINT_NAMES` order), their servo gains, ranges (rad) and
home pose, and turns a joint goal into servo targets that compensate gravity: each arm target is
the goal plus ``qfrc_bias / kp``, so the position servos settle on the goal instead of sagging (a
privileged feed-forward, like a well-tuned real servo's integral term).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from evla_sim.sim import so100


@dataclass(frozen=True)
class ArmServos:
    """The joints of one scene (module docstring): qpos and dof addresses, actuator ids, servo
    gains kp (N m/rad), joint limits (6, 2) rad and the home pose (6,) rad."""

    qadr: np.ndarray
    dadr: np.ndarray
    act: np.ndarray
    kp: np.ndarray
    limits: np.ndarray
    home: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ArmServos:
        act = so100.actuator_ids(model)
        return cls(
            so100.joint_qpos_addresses(model),
            so100.joint_dof_addresses(model),
            act,
            model.actuator_gainprm[act, 0].copy(),
            so100.joint_limits(model),
            so100.home_qpos(model),
        )

    def targets(self, data: mujoco.MjData, q: np.ndarray) -> np.ndarray:
        """Servo targets (rad) that make the servos settle at the joint goal ``q`` (rad) despite
        gravity, clipped to the joint ranges."""
        target = np.array(q, dtype=np.float64, copy=True)
        target[:5] += data.qfrc_bias[self.dadr[:5]] / self.kp[:5]
        return np.clip(target, self.limits[:, 0], self.limits[:, 1])

    def action(self, data: mujoco.MjData, q: np.ndarray) -> np.ndarray:
        """:meth:`targets` as an action: float32 (6,) LeRobot SO100 units."""
        return so100.radians_to_lerobot(self.targets(data, q), self.limits).astype(np.float32)
