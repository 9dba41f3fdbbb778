"""DART noise (evla_sim.data.dart.ActionNoise): its statistics, its determinism, its bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evla_sim.data.dart import ARM_JOINTS, ActionNoise
from evla_sim.robot import CONTROL_DT_S


def _noise_series(noise: ActionNoise, steps: int) -> np.ndarray:
    action = np.zeros(6, np.float32)
    return np.stack([noise(action) for _ in range(steps)])


def test_uncorrelated_noise_is_the_fresh_gaussian_it_always_was():
    """correlation_s=0 draws N(0, std) per arm joint and call from the episode's generator, as
    the datasets recorded before the option were made, and never touches the gripper."""
    got = _noise_series(ActionNoise.for_episode(2.0, 7), 50)
    rng = np.random.default_rng([7, 0xDA27])
    want = np.stack([rng.normal(0.0, 2.0, ARM_JOINTS).astype(np.float32) for _ in range(50)])
    np.testing.assert_array_equal(got[:, :ARM_JOINTS], want)
    assert not got[:, ARM_JOINTS:].any()


def test_correlated_noise_keeps_its_standard_deviation_and_persists_for_its_correlation_time():
    """The Ornstein-Uhlenbeck noise is stationary with the asked standard deviation, and its
    lag-k autocorrelation is exp(-k dt / correlation_s)."""
    std, tau = 1.5, 0.5
    x = _noise_series(ActionNoise(std, np.random.default_rng(0), correlation_s=tau), 40_000)[:, :ARM_JOINTS]
    assert abs(x.std() / std - 1.0) < 0.05
    for lag in (1, 15):
        r = float(np.mean([np.corrcoef(x[:-lag, j], x[lag:, j])[0, 1] for j in range(ARM_JOINTS)]))
        assert abs(r - math.exp(-lag * CONTROL_DT_S / tau)) < 0.05, (lag, r)
    fresh = _noise_series(ActionNoise(std, np.random.default_rng(0)), 5_000)[:, :ARM_JOINTS]
    assert abs(np.corrcoef(fresh[:-1, 0], fresh[1:, 0])[0, 1]) < 0.05


def test_an_episodes_noise_is_deterministic_in_its_seed():
    a = _noise_series(ActionNoise.for_episode(1.0, 3, correlation_s=0.3), 20)
    b = _noise_series(ActionNoise.for_episode(1.0, 3, correlation_s=0.3), 20)
    c = _noise_series(ActionNoise.for_episode(1.0, 4, correlation_s=0.3), 20)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"std_deg": 0.0}, "action_noise_deg must be a finite number > 0"),
        ({"std_deg": 1.0, "correlation_s": -0.1}, "action_noise_correlation_s must be a finite number >= 0"),
        ({"std_deg": 1.0, "correlation_s": float("inf")}, "action_noise_correlation_s must be a finite number >= 0"),
    ],
)
def test_bad_noise_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ActionNoise(rng=np.random.default_rng(0), **kwargs)
