"""Shared pieces of the real-driver tests: a fake SO100 follower (LeRobot's real class over
simulated servos) and small AEDAT4 recordings. No hardware is needed."""

import numpy as np
import pytest

pytest.importorskip("dv_processing")
pytest.importorskip("lerobot.robots.so_follower")
pytest.importorskip("scservo_sdk")

from evla_sim.events.types import make_events, sort_events
from evla_sim.real.aedat4 import CameraFrame, write_aedat4
from evla_sim.real.arm import ArmConfig, So100Arm, make_so100_follower
from evla_sim.real.fake_bus import install_fake_bus, write_calibration_file

W, H = 346, 260


def synthetic_stream(rng: np.random.Generator, duration_us: int = 400_000, rate_hz: float = 200_000, colour=True):
    """Random events over ``duration_us`` and a 30 Hz APS frame stream (frame ends at k/30 s)."""
    n = int(duration_us * rate_hz / 1e6)
    t = np.sort(rng.integers(1, duration_us, n))
    events = sort_events(
        make_events(rng.integers(0, W, n), rng.integers(0, H, n), t, rng.choice(np.array([-1, 1], np.int8), n))
    )
    frames = []
    for k in range(int(duration_us * 30 / 1e6) + 1):
        shape = (H, W, 3) if colour else (H, W)
        frames.append(CameraFrame(rng.integers(0, 256, shape, dtype=np.uint8), round(k * 1e6 / 30), 10_000))
    return events, frames


@pytest.fixture
def replay_file(tmp_path):
    events, frames = synthetic_stream(np.random.default_rng(7))
    path = write_aedat4(tmp_path / "replay.aedat4", events, frames, W, H)
    return path, events, frames


@pytest.fixture
def fake_arm(tmp_path):
    """An So100Arm over LeRobot's SO100Follower whose servos are simulated; returns (arm, chain)."""
    write_calibration_file(tmp_path / "calib", "fake")
    config = ArmConfig(port="/dev/fake-so100", robot_id="fake", calibration_dir=str(tmp_path / "calib"))
    robot = make_so100_follower(config)
    chain = install_fake_bus(robot)
    return So100Arm(config, robot), chain


@pytest.fixture
def fake_leader(tmp_path):
    """LeRobot's SO100Leader over simulated servos, as a LeaderArmPolicy; returns (policy, chain).
    Move the 'hand' with ``chain.servo(name).position = ticks``."""
    from evla_sim.real.teleop import LeaderArmPolicy, LeaderConfig, make_so100_leader

    write_calibration_file(tmp_path / "calib", "leader")
    config = LeaderConfig(port="/dev/fake-leader", leader_id="leader", calibration_dir=str(tmp_path / "calib"))
    teleop = make_so100_leader(config)
    chain = install_fake_bus(teleop)
    return LeaderArmPolicy(config, teleop), chain
