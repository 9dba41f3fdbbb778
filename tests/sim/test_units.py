"""LeRobot SO100 unit conversion."""

import numpy as np
import pytest

from evla_sim.sim import so100


def test_round_trip_vectorised():
    rng = np.random.default_rng(0)
    lim = so100.joint_limits()
    q = rng.uniform(lim[:, 0], lim[:, 1], size=(100, 6))
    a = so100.radians_to_lerobot(q)
    assert a.dtype == np.float64 and a.shape == (100, 6)
    np.testing.assert_allclose(so100.lerobot_to_radians(a), q, atol=1e-12)
    np.testing.assert_allclose(so100.radians_to_lerobot(so100.lerobot_to_radians(a)), a, atol=1e-9)


def test_reference_points():
    lim = so100.joint_limits()
    mid = lim.mean(axis=1)
    np.testing.assert_allclose(so100.radians_to_lerobot(mid)[:5], 0.0, atol=1e-12)
    assert so100.radians_to_lerobot(mid)[5] == pytest.approx(50.0)
    lo = so100.radians_to_lerobot(lim[:, 0])
    hi = so100.radians_to_lerobot(lim[:, 1])
    assert lo[5] == pytest.approx(0.0) and hi[5] == pytest.approx(100.0)  # 0 closed, 100 open
    np.testing.assert_allclose(hi[:5] - lo[:5], np.rad2deg(lim[:5, 1] - lim[:5, 0]))


def test_bad_shape_raises():
    with pytest.raises(ValueError, match="length 6"):
        so100.radians_to_lerobot(np.zeros(5))
    with pytest.raises(ValueError, match="length 6"):
        so100.lerobot_to_radians(np.zeros((2, 7)))


def test_inputs_not_mutated():
    q = np.zeros(6)
    so100.radians_to_lerobot(q)
    so100.lerobot_to_radians(q)
    assert not q.any()
