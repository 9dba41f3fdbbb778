"""EVLA/PickPlace-v0: physics, sensor wiring, stages, reset, vector envs, the expert."""

import functools
import sys

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401
from evla_sim.experts import for_env

from .helpers import servo_targets

SMALL = {"width": 86, "height": 64}


def make(**kwargs):
    return gym.make("EVLA/PickPlace-v0", **{**SMALL, **kwargs})


def hold(obs):
    """An action near the current joint positions (the servos' sag makes it move a little)."""
    return obs["state"].copy()


def test_image_brightness_rises_with_lux():
    means = []
    for lux in (20, 75, 200):
        env = make(lux=lux, width=346, height=260)
        obs, _ = env.reset(seed=0, options={"config": 0})
        means.append(obs["image"].mean())
        env.close()
    assert means[0] < means[1] < means[2]
    assert 40 < means[2] < 80  # the paper: ~60/255 at 200 lux
    assert means[0] < 3  # nearly black-clipped at 20 lux


def test_static_scene_without_noise_makes_no_events_and_motion_makes_many():
    env = make(dvs_noise=False, aps_noise=False)
    obs, _ = env.reset(seed=0, options={"config": 0})
    still = [env.step(servo_targets(env))[0]["events"].size for _ in range(5)]
    assert still == [0] * 5
    target = hold(obs)
    target[0] += 30.0  # swing the shoulder pan by 30 degrees
    moving = [env.step(target)[4]["n_events"] for _ in range(5)]
    assert min(moving[1:]) > 100
    env.close()


def test_renders_adapt_to_motion():
    env = make()
    obs, _ = env.reset(seed=0)
    still = env.step(servo_targets(env))[4]["renders"]
    target = hold(obs)
    target[0] += 40.0
    fast = max(env.step(target)[4]["renders"] for _ in range(4))
    assert still == 1 and fast > still
    env.close()


def test_event_timestamps_lie_in_their_control_step():
    env = make()
    obs, _ = env.reset(seed=0)
    target = hold(obs)
    target[0] += 30.0
    for k in range(1, 4):
        obs, _, _, _, info = env.step(target)
        t = obs["events"]["t"]
        assert t.size and t.min() > round((k - 1) * 1e6 / 30) and t.max() <= info["t_us"] == round(k * 1e6 / 30)
    env.close()


def state_after(seed, n_steps, options=None):
    env = make()
    obs, _ = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(1)
    for _ in range(n_steps):
        obs, *_ = env.step(hold(obs) + rng.normal(0, 5, 6).astype(np.float32))
    data = env.unwrapped.data
    out = (data.qpos.copy(), data.qvel.copy(), data.act.copy(), data.qacc_warmstart.copy())
    env.close()
    return out


def test_reset_restores_the_full_state():
    first = state_after(seed=7, n_steps=15)
    env = make()
    env.reset(seed=99)
    for _ in range(10):
        env.step(env.action_space.sample())
    env.close()
    second = state_after(seed=7, n_steps=15)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


def test_same_env_reset_twice_gives_identical_steps():
    env = make()
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=11, options={"config": 4})
        events = []
        for _ in range(6):
            obs, *_ = env.step(hold(obs) + np.float32(3.0))
            events.append(obs["events"].copy())
        runs.append((env.unwrapped.data.qpos.copy(), events))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    for a, b in zip(runs[0][1], runs[1][1]):
        assert abs(a.size - b.size) <= max(5, 0.02 * a.size)  # same sensor seed; pixels per machine
    env.close()


def test_fixed_configuration_places_the_cube_and_names_its_colour():
    env = make()
    spec = env.unwrapped.task_spec
    for i in (0, 3):
        env.reset(seed=0, options={"config": i})
        placement = spec.configuration(i).objects["cube"]
        np.testing.assert_allclose(env.unwrapped.data.body("cube").xpos[:2], placement.xy_m, atol=2e-3)
        assert placement.color in env.unwrapped.task
    env.close()


def test_random_resets_stay_in_the_spawn_region():
    env = make()
    region = env.unwrapped.task_spec.spawn_region
    for seed in range(5):
        env.reset(seed=seed)
        x, y = env.unwrapped.episode["objects"]["cube"]["xy_m"]
        assert region.x_m[0] <= x <= region.x_m[1] and region.y_m[0] <= y <= region.y_m[1]
    env.close()


def test_random_arm_pose_option_moves_the_arm():
    env = make()
    env.reset(seed=0)
    home = np.array(env.unwrapped.episode["arm_qpos_rad"])
    env.reset(seed=0, options={"random_arm_pose": True})
    assert np.abs(np.array(env.unwrapped.episode["arm_qpos_rad"]) - home).max() > 0.05
    env.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"lux": float("nan")}, "lux must be a finite number >= 0; got nan"),
        ({"lux": -3}, "got -3"),
        ({"exposure_s": 0}, "exposure_s must be a finite number > 0; got 0"),
        ({"sensor_overrides": {"dvs": {"thresold_on": 0.3}}}, "unknown DvsConfig field.*thresold_on"),
        ({"max_renders_per_step": 0}, "max_renders_per_step must be an integer >= 1; got 0"),
        ({"render_mode": "ansi"}, "render_mode must be None or one of"),
    ],
)
def test_bad_kwargs_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make(**kwargs)


def test_human_render_mode_draws_each_step_in_a_window(monkeypatch):
    """``render_mode="human"`` (Gymnasium's convention: the env draws during reset and step,
    ``render()`` returns None), headless through SDL's dummy video driver."""
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = make(render_mode="human")
    obs, _ = env.reset(seed=0, options={"config": 0})
    env.step(hold(obs))
    assert env.render() is None
    shown = pygame.surfarray.array3d(pygame.display.get_surface())  # (W, H, 3)
    np.testing.assert_array_equal(np.swapaxes(shown, 0, 1), env.unwrapped._last_render)
    assert shown.shape == (SMALL["width"], SMALL["height"], 3) and shown.any()
    env.close()
    assert not pygame.display.get_init()


def test_human_render_mode_without_pygame_fails_at_make(monkeypatch):
    """It used to fail only at the first reset(), inside Gymnasium's HumanRendering wrapper."""
    monkeypatch.setitem(sys.modules, "pygame", None)  # import pygame -> ImportError
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"render_mode='human'.*evla-sim\[human\]"):
        make(render_mode="human")


def test_bad_reset_options_are_named():
    env = make()
    with pytest.raises(ValueError, match=r"options\['config'\] must be an integer in 0..9; got 10"):
        env.reset(seed=0, options={"config": 10})
    with pytest.raises(ValueError, match="unknown reset option.*'confg'"):
        env.reset(seed=0, options={"confg": 1})
    env.close()


def test_out_of_range_targets_are_clipped_to_the_joint_limits():
    env = make()
    env.reset(seed=0)
    high = env.action_space.high
    for _ in range(30):
        _obs, *_ = env.step(high * 10)
    ctrl = env.unwrapped.data.ctrl
    np.testing.assert_allclose(ctrl, env.unwrapped._limits[:, 1])
    env.close()


@pytest.mark.parametrize("shared_memory", [True, False])
def test_async_vector_env_with_two_workers_steps(shared_memory):
    # "spawn": this test process may have rendered, and a forked child of a process that has
    # cannot render (tests/envs/test_vector.py checks the default start method in a fresh one)
    make_env = functools.partial(gym.make, "evla_sim:EVLA/PickPlace-v0", **SMALL)
    envs = gym.vector.AsyncVectorEnv([make_env] * 2, shared_memory=shared_memory, context="spawn")
    obs, info = envs.reset(seed=[0, 1])
    assert obs["image"].shape == (2, 64, 86, 3) and len(obs["events"]) == 2
    for _ in range(3):
        obs, _reward, _terminated, _truncated, info = envs.step(envs.action_space.sample())
        assert envs.observation_space.contains(obs)
    assert obs["state"].shape == (2, 6) and "score" in info
    envs.close()


@pytest.mark.parametrize("lux, config", [(200, 0), (20, 6)])
def test_scripted_expert_solves_a_fixed_configuration(lux, config):
    env = make(lux=lux, max_renders_per_step=2)
    expert = for_env(env)
    obs, info = env.reset(seed=0, options={"config": config})
    expert.reset()
    picked_at = None
    total_events = 0
    summed_reward = 0.0
    for step in range(900):
        obs, reward, terminated, _truncated, info = env.step(expert(obs))
        total_events += obs["events"].size
        summed_reward += reward
        if info["stages"]["picked"] and picked_at is None:
            picked_at = step
            assert info["score"] == 0.5 and not info["is_success"]
        if terminated:
            break
    assert info["is_success"] and info["score"] == 1.0 and picked_at is not None
    assert summed_reward == pytest.approx(info["score"])  # lerobot-eval's avg_sum_reward is the partial credit
    assert total_events > 10_000  # its motion drives the event camera
    env.close()


def test_for_env_rejects_unknown_envs():
    with pytest.raises(ValueError, match="no scripted expert for CartPoleEnv"):
        for_env(gym.make("CartPole-v1"))
