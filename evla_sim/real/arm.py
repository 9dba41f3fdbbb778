"""The SO100 follower arm through LeRobot (``lerobot.robots.so_follower``), with the driver's
safety rules.

* ``max_relative_target`` is on by default (:data:`DEFAULT_MAX_RELATIVE_TARGET`): LeRobot
  clips every joint target to at most that far from the joint's present position, so one bad
  action cannot swing the arm across the table. Turning it off must be asked for explicitly
  (``allow_unlimited_motion=True``).
* :meth:`So100Arm.connect` never asks questions: a port with no robot is an error naming the
  port; an arm whose servos do not hold the calibration file's values is an error naming the
  file and the ``lerobot-calibrate`` command. Before the torque comes on, every servo's goal is
  set to its present position, so the arm holds still instead of moving to an old goal.
* :meth:`So100Arm.release` turns the torque off and closes the port (idempotent); the env calls
  it on close, on Ctrl-C and when the camera stream drops.

Units: LeRobot's SO100 with ``use_degrees=True``: the arm joints in degrees about the middle of
each joint's calibrated range, the gripper 0-100 (LeRobot docs, "SO-100"); order
:data:`evla_sim.robot.MOTOR_NAMES`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evla_sim.robot import MOTOR_NAMES

logger = logging.getLogger(__name__)

DEFAULT_MAX_RELATIVE_TARGET = 10.0
"""Largest change of a joint target per action (degrees; gripper percent): 300 deg/s at 30 Hz."""

DEFAULT_ROBOT_ID = "evla_follower"


class RealDeviceError(RuntimeError):
    """A device of the real setup is missing, uncalibrated or stopped answering."""


def _import_lerobot_robot():
    try:
        from lerobot.robots.so_follower import SO100Follower, SO100FollowerConfig
    except ImportError as err:
        raise ImportError("the real SO100 arm needs LeRobot's feetech driver: pip install 'evla-sim[real]'") from err
    return SO100Follower, SO100FollowerConfig


@dataclass(frozen=True)
class ArmConfig:
    """How to reach and drive the follower arm.

    Args:
        port: its serial port (``lerobot-find-port`` tells which), e.g. ``/dev/ttyACM0``.
        robot_id: the calibration's name: LeRobot keeps it in ``<calibration_dir>/<robot_id>.json``.
        calibration_dir: where ``lerobot-calibrate`` saved it (None: LeRobot's default folder,
            ``$HF_LEROBOT_CALIBRATION/robots/so_follower``).
        max_relative_target: the per-action limit (degrees / gripper percent), or None for none,
            which needs ``allow_unlimited_motion=True``.
        allow_unlimited_motion: the explicit consent to run with ``max_relative_target=None``.
    """

    port: str
    robot_id: str = DEFAULT_ROBOT_ID
    calibration_dir: str | None = None
    max_relative_target: float | None = DEFAULT_MAX_RELATIVE_TARGET
    allow_unlimited_motion: bool = False

    def __post_init__(self):
        if not isinstance(self.port, str) or not self.port:
            raise ValueError(f"port must be a serial port name such as '/dev/ttyACM0'; got {self.port!r}")
        if not isinstance(self.robot_id, str) or not self.robot_id or "/" in self.robot_id:
            raise ValueError(f"robot_id must be a non-empty name without '/'; got {self.robot_id!r}")
        m = self.max_relative_target
        if m is None:
            if self.allow_unlimited_motion is not True:
                raise ValueError(
                    "max_relative_target=None turns off the per-step motion limit; refused unless "
                    "allow_unlimited_motion=True (evla-real: --no-motion-limit) asks for it explicitly"
                )
        elif isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) or m <= 0:
            raise ValueError(f"max_relative_target must be a positive number (degrees per action); got {m!r}")
        else:
            object.__setattr__(self, "max_relative_target", float(m))  # LeRobot takes a float or a dict only

    def lerobot_config(self):
        """LeRobot's ``SO100FollowerConfig`` for this arm (degrees, torque off on disconnect)."""
        _, config_cls = _import_lerobot_robot()
        return config_cls(
            port=self.port,
            id=self.robot_id,
            calibration_dir=None if self.calibration_dir is None else Path(self.calibration_dir),
            use_degrees=True,
            max_relative_target=self.max_relative_target,
            disable_torque_on_disconnect=True,
        )


def make_so100_follower(config: ArmConfig):
    """LeRobot's ``SO100Follower`` for ``config`` (not connected)."""
    robot_cls, _ = _import_lerobot_robot()
    return robot_cls(config.lerobot_config())


class So100Arm:
    """The follower arm: connect, read the joints, send targets, release.

    Args:
        config: the :class:`ArmConfig`.
        robot: a LeRobot SO100 follower to use instead of building one from ``config`` (tests
            give one whose bus is :func:`evla_sim.real.fake_bus.install_fake_bus`'s).
        dry_run: read the joints but never write to the servos: ``connect`` leaves the torque
            as it is, ``send`` returns what it would send (after the same ``max_relative_target``
            clipping as LeRobot's ``send_action``) without sending, ``release`` only closes the port.
    """

    def __init__(self, config: ArmConfig, robot=None, dry_run: bool = False):
        self.config = config
        self.robot = make_so100_follower(config) if robot is None else robot
        self.dry_run = bool(dry_run)
        self.connected = False

    @property
    def port(self) -> str:
        return self.config.port

    def connect(self) -> None:
        """Open the port, check the calibration and configure the servos (torque on)."""
        if self.connected:
            return
        bus = self.robot.bus
        try:
            bus.connect()
        except (ConnectionError, OSError) as err:
            raise RealDeviceError(
                f"no SO100 follower answers on port {self.port!r} ({str(err).strip().splitlines()[0]}); "
                f"check the cable and the power supply, and find the port with `lerobot-find-port`"
            ) from None
        except RuntimeError as err:  # LeRobot's handshake: missing motors, mixed firmware
            raise RealDeviceError(f"the servos on port {self.port!r} do not form an SO100: {err}") from None
        try:
            calibrated = bool(self.robot.calibration) and bus.is_calibrated
        except (ConnectionError, RuntimeError) as err:
            self._close_port()
            raise RealDeviceError(f"cannot read the calibration of the arm on {self.port!r}: {err}") from None
        if not calibrated:
            self._close_port()
            path = self.robot.calibration_fpath
            what = (
                "no calibration file" if not path.is_file() else "the servos do not hold the calibration file's values"
            )
            raise RealDeviceError(
                f"the SO100 on {self.port!r} is not calibrated ({what}: {path}); run `lerobot-calibrate "
                f"--robot.type=so100_follower --robot.port={self.port} --robot.id={self.config.robot_id}`"
                + (
                    ""
                    if self.config.calibration_dir is None
                    else f" --robot.calibration_dir={self.config.calibration_dir}"
                )
            )
        if not self.dry_run:
            # A servo holds its last goal register: make it the present position before the torque
            # comes on, or the arm would jump to wherever an earlier run left its goals.
            present = bus.sync_read("Present_Position", normalize=False, num_retry=self.robot.config.num_read_retries)
            bus.sync_write("Goal_Position", present, normalize=False)
            self.robot.configure()  # torque off while writing the servo settings, then on
        self.connected = True

    def _close_port(self) -> None:
        try:
            self.robot.bus.port_handler.closePort()
        except Exception as err:  # noqa: BLE001  (closing is best effort after a failed connect)
            logger.warning("closing %s failed: %s", self.port, err)

    def read_state(self) -> np.ndarray:
        """Present joint positions, float32 (6,), LeRobot SO100 units, order ``MOTOR_NAMES``."""
        obs = self.robot.get_observation()
        return np.array([obs[k] for k in MOTOR_NAMES], dtype=np.float32)

    def send(self, action: np.ndarray) -> np.ndarray:
        """Send joint targets (6,) in LeRobot units; returns what was sent after LeRobot's
        ``max_relative_target`` clipping (float32 (6,))."""
        goal = {k: float(v) for k, v in zip(MOTOR_NAMES, action, strict=True)}
        if self.dry_run:
            sent = self._would_send(goal)
        else:
            sent = self.robot.send_action(goal)
        return np.array([sent[k] for k in MOTOR_NAMES], dtype=np.float32)

    def _would_send(self, goal: dict[str, float]) -> dict[str, float]:
        """What ``SO100Follower.send_action`` would write, computed as it does, without writing."""
        from lerobot.robots.utils import ensure_safe_goal_position

        if self.config.max_relative_target is None:
            return goal
        present = self.robot.bus.sync_read("Present_Position", num_retry=self.robot.config.num_read_retries)
        pairs = {k.removesuffix(".pos"): (g, present[k.removesuffix(".pos")]) for k, g in goal.items()}
        safe = ensure_safe_goal_position(pairs, self.config.max_relative_target)
        return {f"{m}.pos": v for m, v in safe.items()}

    def release(self) -> None:
        """Torque off on every servo and close the port (idempotent). A bus that no longer
        answers is logged, and the port is closed anyway."""
        if not self.connected:
            return
        self.connected = False
        if self.dry_run:
            self._close_port()
            return
        try:
            self.robot.bus.disconnect(disable_torque=True)
        except Exception as err:  # noqa: BLE001  (release must always close the port)
            logger.error("could not turn the torque off on %s: %s; switch the arm's power off", self.port, err)
            self._close_port()


ArmFactory = Callable[[ArmConfig], So100Arm]
