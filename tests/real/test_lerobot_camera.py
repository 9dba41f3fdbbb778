"""The DAVIS346 LeRobot camera plugin on an AEDAT4 replay: APS frames, event frames and raw
events, and LeRobot's own SO100Follower reading it in get_observation."""

import time

import numpy as np
import pytest

from evla_sim.events import EventFrameBuilder, EventFrameSpec
from evla_sim.real.lerobot_camera import Davis346Camera, Davis346CameraConfig
from tests.real.conftest import H, W


def test_aps_output_returns_the_recordings_frames(replay_file):
    path, events, frames = replay_file
    camera = Davis346Camera(Davis346CameraConfig(replay=str(path)))
    with camera:
        time.sleep(0.1)
        image = camera.read_latest()
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        newest = [f for f in frames if f.t_us <= camera.image_t_us][-1]
        assert camera.image_t_us >= 100_000 and np.array_equal(image, newest.image)
        nxt = camera.async_read(timeout_ms=200)  # the next frame, 1/30 s later
        assert any(np.array_equal(nxt, f.image) for f in frames[2:8]) and not np.array_equal(nxt, image)
        raw = camera.read_events()
        assert raw.size and np.array_equal(raw, events[: raw.size])  # every event so far, in order


def test_event_frame_output_is_the_builders_frame(replay_file):
    path, events, _frames = replay_file
    config = Davis346CameraConfig(replay=str(path), output="event_frame", event_window_size=500)
    camera = Davis346Camera(config)
    with camera:
        time.sleep(0.05)
        frame = camera.read_latest()
        t_us = camera.image_t_us
    builder = EventFrameBuilder(EventFrameSpec(window_size=500), H, W, bayer=True)
    builder.append(events[events["t"] <= t_us])
    assert frame.shape == (H, W, 3) and frame.any() and np.array_equal(frame, builder.frame(t_us))


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="output"):
        Davis346CameraConfig(output="depth")
    with pytest.raises(ValueError, match="346x260"):
        Davis346CameraConfig(width=640, height=480)
    with pytest.raises(ValueError, match="representation"):
        Davis346CameraConfig(representation="rgb")


def test_the_so100_follower_reads_it_as_its_wrist_camera(replay_file, tmp_path):
    """LeRobot builds the camera from the registered config type and reads it in get_observation."""
    from lerobot.robots.so_follower import SO100Follower, SO100FollowerConfig

    from evla_sim.real.fake_bus import install_fake_bus, write_calibration_file

    write_calibration_file(tmp_path, "cam")
    config = SO100FollowerConfig(
        port="/dev/fake-so100",
        id="cam",
        calibration_dir=tmp_path,
        max_relative_target=10.0,
        cameras={"wrist": Davis346CameraConfig(replay=str(replay_file[0]))},
    )
    robot = SO100Follower(config)
    assert isinstance(robot.cameras["wrist"], Davis346Camera)
    assert robot.observation_features["wrist"] == (H, W, 3)
    chain = install_fake_bus(robot)
    robot.connect(calibrate=False)
    try:
        obs = robot.get_observation()
        assert obs["wrist"].shape == (H, W, 3) and obs["shoulder_pan.pos"] == pytest.approx(0.0)
    finally:
        robot.disconnect()
    assert not any(chain.torque_enabled.values())
