"""The real env on AEDAT4 replays and LeRobot's real SO100Follower over simulated servos: the
same spaces as the sim, the whole event path (replay -> env -> the one rollout loop -> the
policy's EventFrameBuilder frame), safety (max_relative_target on, torque released on close,
Ctrl-C and a dropped stream) and errors that name the port or the file."""

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401
from evla_sim.events import EventFrameBuilder, EventFrameSpec
from evla_sim.real.arm import ArmConfig, RealDeviceError, So100Arm, make_so100_follower
from evla_sim.real.camera import Aedat4Replay, CameraStreamError
from evla_sim.real.env import RealSo100Env
from evla_sim.real.fake_bus import FakeServoChain, install_fake_bus
from evla_sim.robot import step_time_us
from evla_sim.rollout import run_episode
from tests.real.conftest import H, W


class Hold:
    """A policy that holds a fixed target and reads the event frame like a learned one."""

    def __init__(self, target, spec=None, raise_at=None):
        self.target = np.asarray(target, np.float32)
        self.event_frame = spec
        self.done = False
        self.queued_actions = 0
        self.frames = []
        self.raise_at = raise_at

    def reset(self):
        self.frames = []

    def __call__(self, obs):
        if self.raise_at is not None and len(self.frames) == self.raise_at:
            raise KeyboardInterrupt
        self.frames.append(obs.get("event_frame"))
        return self.target


def test_spaces_are_the_sims(replay_file, fake_arm):
    sim = gym.make("EVLA/PickPlace-v0")
    real = RealSo100Env(fake_arm[0], Aedat4Replay(replay_file[0]))
    try:
        assert real.action_space == sim.action_space
        assert real.observation_space["image"] == sim.observation_space["image"]
        assert real.observation_space["state"] == sim.observation_space["state"]
        assert real.observation_space["events"] == sim.observation_space["events"]
        obs, info = real.reset()
        assert real.observation_space.contains(obs) and info["t_us"] == 0
    finally:
        sim.close()
        real.close()


def test_the_event_path_matches_the_recording_and_the_policy_sees_the_sim_frame(replay_file, fake_arm):
    """Every event of the replay reaches the observations once, in its control step's window
    (t_{k-1}, t_k]; the policy's event frame is the EventFrameBuilder's frame of those events."""
    path, events, frames = replay_file
    arm, chain = fake_arm
    spec = EventFrameSpec(window="recent_count", window_size=2000, representation="count")
    env = RealSo100Env(arm, Aedat4Replay(path), max_episode_steps=10)
    seen = []

    class Keep:
        def on_reset(self, step):
            seen.append((step.index, np.array(step.obs["events"]), step.obs["image"]))

        on_step = on_reset

        def on_action(self, step, action):
            pass

        def on_end(self, outcome):
            pass

    policy = Hold([20, 0, 0, 0, 0, 60], spec)
    with env:
        outcome = run_episode(env, policy, observers=[Keep()])
    assert outcome.steps == 10 and outcome.end == "time limit"
    for k, ev, image in seen:
        lo, hi = (step_time_us(k - 1), step_time_us(k)) if k else (-1, 0)
        want = events[(events["t"] > lo) & (events["t"] <= hi)] if k else events[:0]
        assert np.array_equal(ev, want)
        newest = [f for f in frames if f.t_us <= step_time_us(k)][-1]
        assert np.array_equal(image, newest.image)
    builder = EventFrameBuilder(spec, H, W, bayer=True)
    for k, ev, _ in seen[:-1]:
        builder.append(ev)
        assert np.array_equal(policy.frames[k], builder.frame(step_time_us(k)))
    assert not any(chain.torque_enabled.values())  # released on close


def test_max_relative_target_limits_each_step(replay_file, fake_arm):
    arm, _chain = fake_arm
    env = RealSo100Env(arm, Aedat4Replay(replay_file[0]))
    with env:
        obs, _ = env.reset()
        target = obs["state"].copy()
        target[0] += 45.0
        _, _, _, _, info = env.step(target)
        assert info["sent_action"][0] == pytest.approx(obs["state"][0] + 10.0)  # LeRobot's clip, 10 deg
        for _ in range(8):
            obs, *_ = env.step(target)
        assert obs["state"][0] == pytest.approx(target[0], abs=0.5)  # and it gets there step by step


def test_unlimited_motion_is_refused_unless_asked():
    with pytest.raises(ValueError, match="allow_unlimited_motion"):
        ArmConfig(port="/dev/x", max_relative_target=None)
    assert ArmConfig(port="/dev/x", max_relative_target=None, allow_unlimited_motion=True).max_relative_target is None
    with pytest.raises(ValueError, match="positive number"):
        ArmConfig(port="/dev/x", max_relative_target=-3)


def test_torque_is_released_on_ctrl_c_in_the_loop(replay_file, fake_arm):
    arm, chain = fake_arm
    env = RealSo100Env(arm, Aedat4Replay(replay_file[0]))
    with pytest.raises(KeyboardInterrupt), env:
        run_episode(env, Hold([0, 0, 0, 0, 0, 50], raise_at=3))
    assert not any(chain.torque_enabled.values()) and not chain.is_open


def test_torque_is_released_on_ctrl_c_inside_a_step(replay_file, fake_arm, monkeypatch):
    arm, chain = fake_arm
    camera = Aedat4Replay(replay_file[0])
    env = RealSo100Env(arm, camera)
    env.reset()
    assert all(chain.torque_enabled.values())

    def interrupted(t_us):
        raise KeyboardInterrupt

    monkeypatch.setattr(camera, "read_until", interrupted)
    with pytest.raises(KeyboardInterrupt):
        env.step(np.zeros(6, np.float32))
    assert not any(chain.torque_enabled.values()) and env.released  # before anyone called close()
    env.close()


def test_torque_is_released_when_the_camera_stream_drops(replay_file, fake_arm):
    """The replay ends after 0.4 s (12 steps): the step that asks past it raises and lets go."""
    arm, chain = fake_arm
    env = RealSo100Env(arm, Aedat4Replay(replay_file[0]))
    env.reset()
    with pytest.raises(CameraStreamError, match="ended"):
        for _ in range(100):
            env.step(np.zeros(6, np.float32))
    assert not any(chain.torque_enabled.values()) and not chain.is_open
    env.close()


def test_no_robot_on_the_port_names_it(tmp_path, replay_file):
    """LeRobot's real serial bus on a port that does not exist, then a simulated empty port."""
    config = ArmConfig(port=str(tmp_path / "ttyACM9"), robot_id="none", calibration_dir=str(tmp_path))
    with pytest.raises(RealDeviceError, match="ttyACM9.*lerobot-find-port"):
        So100Arm(config).connect()
    robot = make_so100_follower(config)
    install_fake_bus(robot, FakeServoChain(config.port, present=False))
    env = RealSo100Env(So100Arm(config, robot), Aedat4Replay(replay_file[0]))
    with pytest.raises(RealDeviceError, match="no SO100 follower answers on port"):
        env.reset()
    env.close()


def test_an_uncalibrated_arm_is_refused_with_the_command_to_run(tmp_path):
    config = ArmConfig(port="/dev/fake-so100", robot_id="nocal", calibration_dir=str(tmp_path))
    robot = make_so100_follower(config)
    chain = install_fake_bus(robot, calibrated=False)
    with pytest.raises(RealDeviceError, match="not calibrated.*lerobot-calibrate --robot.type=so100_follower"):
        So100Arm(config, robot).connect()
    assert not any(chain.torque_enabled.values()) and not chain.is_open


def test_recorded_speed_replay_takes_the_recorded_time(replay_file, fake_arm):
    import time

    arm, _ = fake_arm
    env = RealSo100Env(arm, Aedat4Replay(replay_file[0], realtime=True))
    with env:
        env.reset()
        start = time.perf_counter()
        for _ in range(6):
            env.step(np.zeros(6, np.float32))
        assert time.perf_counter() - start >= 0.19  # 6 steps of 1/30 s


def test_bad_actions_are_named(replay_file, fake_arm):
    env = RealSo100Env(fake_arm[0], Aedat4Replay(replay_file[0]))
    with env:
        env.reset()
        with pytest.raises(ValueError, match="finite"):
            env.step([np.nan] * 6)
        with pytest.raises(ValueError, match="shape"):
            env.step([0.0] * 5)


def test_observations_are_in_the_space_and_do_not_share_memory(replay_file, fake_arm):
    env = RealSo100Env(fake_arm[0], Aedat4Replay(replay_file[0]))
    with env:
        first, _ = env.reset()
        second, *_ = env.step(first["state"])
        third, *_ = env.step(first["state"])
        for obs in (first, second, third):
            assert env.observation_space.contains(obs)
        for key in ("image", "state", "events"):
            assert not np.shares_memory(second[key], third[key])
        assert second["events"].size and not np.array_equal(second["image"], third["image"])


def test_connecting_holds_the_arm_where_it_is(fake_arm):
    """A goal register left by an earlier run (here 90 degrees away) is overwritten with the
    present position before the torque comes on: the arm does not jump."""
    arm, chain = fake_arm
    pan = chain.servo("shoulder_pan")
    pan.set("Goal_Position", pan.position + 1024)
    arm.connect()
    assert pan.torque_enabled and pan.get("Goal_Position") == pan.position
    start = arm.read_state()
    for _ in range(5):
        assert arm.read_state()[0] == pytest.approx(start[0])
    arm.release()


def test_a_bus_that_stops_answering_is_an_error_and_the_port_is_closed(replay_file, fake_arm, caplog):
    """A pulled cable mid-episode: LeRobot's read fails, the env tries to release the arm, the
    torque-off cannot reach the servos (logged, with what to do) and the port is closed anyway."""
    arm, chain = fake_arm
    env = RealSo100Env(arm, Aedat4Replay(replay_file[0]))
    obs, _ = env.reset()
    chain.unplugged = True
    with pytest.raises(ConnectionError, match="Failed to sync read 'Present_Position'"):
        env.step(obs["state"])
    assert not chain.is_open and env.released
    assert "could not turn the torque off on /dev/fake-so100" in caplog.text and "power off" in caplog.text
    env.close()
