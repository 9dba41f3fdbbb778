"""The extra shot noise of a darker scene (:mod:`evla_sim.sensors.relight_events`) against the
DVS itself: a still EVLA/PickPlace-v0 scene (the env's defaults: 346x260, Bayer, noise on) whose
events are almost all noise gives, at 200 or 40 lux plus the predicted extra noise, the event
rate the env's own DVS gives at the lower lux; the Poisson draws have the rates' mean, are the
newest ones when capped, and fall on the pixels in proportion to their rates."""

import gymnasium as gym
import numpy as np
import pytest

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.sensors import DvsConfig
from evla_sim.sensors.relight_events import extra_noise_rate_hz, noise_events, shot_noise_rate_hz

from ..envs.helpers import servo_targets

TASK = "EVLA/PickPlace-v0"
STEPS, SETTLE = 40, 10  # control steps held still; the first SETTLE are not counted (the servos settle)


def still_scene(lux: float) -> tuple[float, np.ndarray, object]:
    """(events per second while the arm holds still, the last APS frame, the camera config)."""
    env = gym.make(TASK, lux=lux)
    try:
        obs, _ = env.reset(seed=3)
        hold, n = servo_targets(env), 0
        for i in range(STEPS):
            obs, *_ = env.step(hold)
            n += obs["events"].size if i >= SETTLE else 0
        return n / ((STEPS - SETTLE) / 30.0), obs["image"], env.unwrapped.sensor_config
    finally:
        env.close()


@pytest.fixture(scope="module")
def scenes():
    return {lux: still_scene(lux) for lux in (200.0, 40.0, 20.0, 5.0)}


@pytest.mark.parametrize("source, target", [(200.0, 40.0), (200.0, 20.0), (200.0, 5.0), (40.0, 20.0), (40.0, 5.0)])
def test_the_extra_noise_gives_the_event_rate_of_the_lower_lux(scenes, source, target):
    """Within 6 % (measured: 0.2-4.3 %) of 1.8-18 times the source's rate; from 40 lux most of
    the APS frame is black-clipped, so this checks the clipped pixels' middle-of-interval too."""
    rate, frame, camera = scenes[source]
    want, _, _ = scenes[target]
    predicted = rate + extra_noise_rate_hz(frame, source, target, camera).sum()
    assert want > 1.5 * rate  # the noise to be predicted is a large part of the events
    assert predicted == pytest.approx(want, rel=0.06)


def test_no_extra_noise_at_the_same_or_a_higher_lux(scenes):
    _, frame, camera = scenes[200.0]
    for target in (200.0, 400.0):
        assert not extra_noise_rate_hz(frame, 200.0, target, camera).any()


def test_the_rate_is_the_simulators_and_falls_with_the_light():
    dvs = DvsConfig()
    lux = np.array([0.05, 0.5, 5.0, 50.0, 500.0])
    fc = np.minimum(dvs.cutoff_hz_per_lux * lux, dvs.cutoff_max_hz)
    want = dvs.shot_noise_hz_at_1lux / lux * fc / (fc + dvs.shot_noise_knee_hz)
    got = shot_noise_rate_hz(lux, dvs)
    np.testing.assert_allclose(got, want)
    assert np.all(np.diff(got) < 0)
    assert not shot_noise_rate_hz(lux, DvsConfig(noise=False)).any()


def test_noise_events_are_poisson_in_the_rates_proportion():
    rate = np.zeros((4, 5))
    rate[1, 2], rate[3, 0] = 300.0, 100.0  # 400 Hz in all
    ev = noise_events(rate, 0, 2_000_000, np.random.default_rng(0))  # 2 s: 800 events expected
    assert abs(ev.size - 800) < 4 * np.sqrt(800)
    assert np.all(np.diff(ev["t"]) >= 0) and ev["t"].min() > 0 and ev["t"].max() <= 2_000_000
    assert set(zip(ev["y"].tolist(), ev["x"].tolist())) == {(1, 2), (3, 0)}
    assert ((ev["y"] == 1).mean()) == pytest.approx(0.75, abs=0.06)
    assert (ev["p"] == 1).mean() == pytest.approx(0.5, abs=0.06) and set(ev["p"].tolist()) == {-1, 1}
    newest = noise_events(rate, 0, 2_000_000, np.random.default_rng(1), max_events=50)
    assert newest.size == 50 and np.all(np.diff(newest["t"]) >= 0)
    assert 2_000_000 - newest["t"].min() == pytest.approx(50 / 400 * 1e6, rel=0.4)  # the newest 50: ~125 ms
    again = noise_events(rate, 0, 2_000_000, np.random.default_rng(1), max_events=50)
    assert np.array_equal(newest, again)
    assert noise_events(rate, 0, 1_000, np.random.default_rng(2), max_events=5000).size < 5000  # capped by time
    assert noise_events(np.zeros((4, 5)), 0, 10**6, np.random.default_rng(0)).size == 0


@pytest.mark.parametrize("bad", [np.full((2, 2), -1.0), np.full((2, 2), np.nan), np.ones(4)])
def test_a_bad_rate_map_is_named(bad):
    with pytest.raises(ValueError, match="rate_hz must be an"):
        noise_events(bad, 0, 1000, np.random.default_rng(0))


def test_a_bad_lux_is_named(scenes):
    _, frame, camera = scenes[200.0]
    with pytest.raises(ValueError, match="target_lux must be a finite number > 0.*got -5"):
        extra_noise_rate_hz(frame, 200.0, -5, camera)
    with pytest.raises(ValueError, match="max_events must be None or an integer"):
        noise_events(np.ones((2, 2)), 0, 1000, np.random.default_rng(0), max_events=2.5)
