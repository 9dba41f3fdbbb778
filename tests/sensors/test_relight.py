"""Relighting an APS frame (:func:`evla_sim.sensors.relight.relight_aps_frame`) gives the frame
the env renders of the same state at the lower lux: real EVLA/PickPlace-v0 frames (the env's
defaults: 346x260, Bayer, noise on) at 200 lux relit to 40, 20 and 5 lux against the env's own
frames at those lux, same seed and actions; plus determinism, the noise-free round trip and the
argument errors."""

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.sensors import ApsConfig, Davis346Config
from evla_sim.sensors.relight import frame_to_lux_seconds, relight_aps_frame

from ..envs.helpers import servo_targets

TASK = "EVLA/PickPlace-v0"
SOURCE_LUX = 200.0
SEED = 3
TURN = np.array([4.0, -2.0, 0.0, 0.0, 0.0, 0.0], np.float32)  # per step: the pan and the shoulder move


def env_frames(lux: float, steps: int = 2, **kwargs) -> tuple[list[np.ndarray], Davis346Config]:
    """The APS frame after the reset and after ``steps`` steps of a fixed motion (blurred), and
    the env's camera configuration."""
    env = gym.make(TASK, lux=lux, **kwargs)
    try:
        obs, _ = env.reset(seed=SEED)
        frames = [obs["image"]]
        action = servo_targets(env)
        for _ in range(steps):
            action = action + TURN
            obs, *_ = env.step(action)
        frames.append(obs["image"])
        return frames, env.unwrapped.sensor_config
    finally:
        env.close()


@pytest.fixture(scope="module")
def source():
    return env_frames(SOURCE_LUX)


def assert_like_rendered(relit: np.ndarray, rendered: np.ndarray) -> None:
    """Mean within 10 % (relative; 0.005 DN absolute where the rendered frame is all but
    black). Zero fraction within 10 % relative; where most pixels are zero (fraction > 0.5) the
    non-zero fraction is compared instead (within 10 %, or 0.001 = ~90 pixels absolute), as a
    relative tolerance on a fraction near 1 would accept any frame."""
    assert relit.dtype == np.uint8 and relit.shape == rendered.shape
    assert relit.mean() == pytest.approx(rendered.mean(), rel=0.10, abs=0.005)
    zeros, want = float((relit == 0).mean()), float((rendered == 0).mean())
    if want > 0.5:
        assert 1 - zeros == pytest.approx(1 - want, rel=0.10, abs=0.001)
    else:
        assert zeros == pytest.approx(want, rel=0.10)


@pytest.mark.parametrize("lux", [40.0, 20.0, 5.0])
def test_a_relit_frame_matches_the_frame_rendered_at_that_lux(source, lux):
    lit, camera = source
    assert camera.bayer  # the env's default colour filter
    rendered, _ = env_frames(lux)
    rng = np.random.default_rng(0)
    for frame, want in zip(lit, rendered):
        assert_like_rendered(relight_aps_frame(frame, SOURCE_LUX, lux, rng, camera), want)
    if lux == 20.0:  # mostly black-clipped, not all zero, as the sensor's own frame
        relit = relight_aps_frame(lit[0], SOURCE_LUX, lux, rng, camera)
        assert 0.9 < (relit == 0).mean() < 1.0 and relit.mean() < 0.1 * lit[0].mean()


def test_an_rgb_frame_is_relit_as_one():
    """``bayer=False`` (three independent channels): the same agreement at 20 lux."""
    (lit, *_), camera = env_frames(SOURCE_LUX, steps=0, bayer=False)
    (rendered, *_), _ = env_frames(20.0, steps=0, bayer=False)
    assert not camera.bayer
    assert_like_rendered(relight_aps_frame(lit, SOURCE_LUX, 20.0, np.random.default_rng(0), camera), rendered)


def test_the_same_generator_state_gives_the_same_frame(source):
    (frame, _), camera = source
    a = relight_aps_frame(frame, SOURCE_LUX, 40.0, np.random.default_rng(7), camera)
    b = relight_aps_frame(frame, SOURCE_LUX, 40.0, np.random.default_rng(7), camera)
    c = relight_aps_frame(frame, SOURCE_LUX, 40.0, np.random.default_rng(8), camera)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)  # the noise is the generator's


@pytest.mark.parametrize("bayer", [False, True])
def test_without_noise_relighting_at_the_same_lux_keeps_the_frame(bayer):
    """The inverse of the noise-free readout is exact up to the 8-bit rounding, which the
    readout's own rounding undoes: every value (0..255, saturation included) comes back; a
    Bayer frame keeps each pixel's own channel (the others are the demosaic's)."""
    quiet = Davis346Config(width=32, height=16, bayer=bayer, aps=ApsConfig(noise=False, fixed_pattern_noise=False))
    image = np.arange(16 * 32 * 3).reshape(16, 32, 3).astype(np.uint8)  # every 8-bit value
    out = relight_aps_frame(image, 100.0, 100.0, np.random.default_rng(0), quiet)
    if bayer:
        channel = (np.arange(32)[None, :] & 1) + (np.arange(16)[:, None] & 1)
        own = np.take_along_axis(image, channel[:, :, None], axis=2)
        np.testing.assert_array_equal(np.take_along_axis(out, channel[:, :, None], axis=2), own)
        assert frame_to_lux_seconds(image, quiet).shape == (16, 32, 1)
    else:
        np.testing.assert_array_equal(out, image)
    saturated = np.full((16, 32, 3), 255, np.uint8)  # the full well: a lower bound, halved
    half = relight_aps_frame(saturated, 100.0, 50.0, np.random.default_rng(0), quiet)
    aps = quiet.aps
    want = (aps.full_well_e / 2 * aps.conversion_gain_dn_per_e - aps.black_level_dn) * 255 / 983  # ~122
    assert np.all(half == half[0, 0, 0]) and abs(int(half[0, 0, 0]) - want) <= 1


def test_bad_arguments_are_value_errors_naming_the_value():
    camera = Davis346Config(width=8, height=6, bayer=True)
    frame = np.zeros((6, 8, 3), np.uint8)
    rng = np.random.default_rng(0)
    for bad in (0, -5.0, math.nan, math.inf, True, "20", None):
        with pytest.raises(ValueError, match=rf"source_lux must be a finite number > 0 \(lux\); got {bad!r}"):
            relight_aps_frame(frame, bad, 10.0, rng, camera)
        with pytest.raises(ValueError, match=rf"target_lux must be .*got {bad!r}"):
            relight_aps_frame(frame, 200.0, bad, rng, camera)
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator; got int"):
        relight_aps_frame(frame, 200.0, 10.0, 0, camera)
    with pytest.raises(ValueError, match="config must be a Davis346Config; got NoneType"):
        relight_aps_frame(frame, 200.0, 10.0, rng, None)
    with pytest.raises(ValueError, match="must be uint8 .*got dtype float32"):
        relight_aps_frame(frame.astype(np.float32), 200.0, 10.0, rng, camera)
    with pytest.raises(ValueError, match=r"camera's shape \(6, 8, 3\).*got \(8, 6, 3\)"):
        relight_aps_frame(np.zeros((8, 6, 3), np.uint8), 200.0, 10.0, rng, camera)
    with pytest.raises(ValueError, match="numpy array .*got list"):
        relight_aps_frame(frame.tolist(), 200.0, 10.0, rng, camera)
    brighter = relight_aps_frame(frame, 10.0, 200.0, rng, dataclasses.replace(camera, bayer=False))  # allowed
    assert brighter.shape == (6, 8, 3)
