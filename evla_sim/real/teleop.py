"""The SO100 leader arm (LeRobot's ``lerobot.teleoperators.so_leader``) as a policy: each control
step's action is the leader's joint positions, the follower's targets. With it the one rollout
loop records teleoperated demonstrations exactly as it records the sim's expert.

Units: LeRobot's SO100 (``use_degrees=True``): degrees about mid-range, gripper 0-100.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evla_sim.real.arm import RealDeviceError
from evla_sim.robot import MOTOR_NAMES

DEFAULT_LEADER_ID = "evla_leader"


@dataclass(frozen=True)
class LeaderConfig:
    """How to reach the leader arm: its serial port, calibration name and folder (as
    ``lerobot-calibrate --teleop.type=so100_leader`` saved it)."""

    port: str
    leader_id: str = DEFAULT_LEADER_ID
    calibration_dir: str | None = None

    def __post_init__(self):
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"the leader's port must be a serial port name such as '/dev/ttyACM1'; got {self.port!r}")

    def lerobot_config(self):
        try:
            from lerobot.teleoperators.so_leader import SO100LeaderConfig
        except ImportError as err:
            raise ImportError(
                "the SO100 leader arm needs LeRobot's feetech driver: pip install 'evla-sim[real]'"
            ) from err
        return SO100LeaderConfig(
            port=self.port,
            id=self.leader_id,
            calibration_dir=None if self.calibration_dir is None else Path(self.calibration_dir),
            use_degrees=True,
        )


def make_so100_leader(config: LeaderConfig):
    """LeRobot's ``SO100Leader`` for ``config`` (not connected)."""
    from lerobot.teleoperators.so_leader import SO100Leader

    return SO100Leader(config.lerobot_config())


class LeaderArmPolicy:
    """A :class:`evla_sim.rollout.Policy` that returns the leader arm's joint positions.

    Args:
        config: the :class:`LeaderConfig`.
        teleop: a LeRobot SO100 leader to use instead of building one (tests give one on a
            fake bus).
    """

    event_frame = None
    done = False
    queued_actions = 0

    def __init__(self, config: LeaderConfig, teleop=None):
        self.config = config
        self.teleop = make_so100_leader(config) if teleop is None else teleop
        self.connected = False

    def connect(self) -> None:
        """Open the port and check the calibration (the leader's torque stays off: it is moved by hand)."""
        if self.connected:
            return
        bus = self.teleop.bus
        try:
            bus.connect()
        except (ConnectionError, OSError) as err:
            raise RealDeviceError(
                f"no SO100 leader answers on port {self.config.port!r} ({str(err).strip().splitlines()[0]}); "
                f"find the port with `lerobot-find-port`"
            ) from None
        if not (self.teleop.calibration and bus.is_calibrated):
            bus.port_handler.closePort()
            raise RealDeviceError(
                f"the SO100 leader on {self.config.port!r} is not calibrated ({self.teleop.calibration_fpath}); run "
                f"`lerobot-calibrate --teleop.type=so100_leader --teleop.port={self.config.port} "
                f"--teleop.id={self.config.leader_id}`"
            )
        self.teleop.configure()
        self.connected = True

    def reset(self) -> None:
        self.connect()

    def __call__(self, obs) -> np.ndarray:
        action = self.teleop.get_action()
        return np.array([action[k] for k in MOTOR_NAMES], dtype=np.float32)

    def close(self) -> None:
        if self.connected:
            self.connected = False
            self.teleop.bus.disconnect(disable_torque=True)
