"""Damped-least-squares IK for the tcp."""

import mujoco
import numpy as np
import pytest

from evla_sim.sim import ik, so100


def _workspace_targets(task):
    h = task["table_height_m"]
    xs = np.linspace(*task["spawn_region"]["x_m"], 4)
    ys = np.linspace(*task["spawn_region"]["y_m"], 4)
    for x in xs:
        for y in ys:
            for dz in (0.016, 0.04, 0.06):
                yield np.array([x, y, h + dz]), float(np.arctan2(y, x) + np.pi / 2 + 0.3)
    cx, cy = task["cup"]["xy_m"]
    for dz in (0.06, 0.075):
        yield np.array([cx, cy, h + dz]), 0.5


def test_reaches_workspace_within_2mm_pointing_down(pick_place, task):
    model, data = pick_place
    qpos_before = data.qpos.copy()
    for target, yaw in _workspace_targets(task):
        res = ik.solve_ik(model, data, target, ik.downward_rotation(yaw))
        assert res.pos_error_m < 2e-3, f"target {target}: error {res.pos_error_m * 1e3:.2f} mm"
        assert res.rot_error_rad < 0.01
        # The solution is within limits and really puts the tcp there.
        lim = so100.joint_limits(model)[:5]
        assert np.all(res.q >= lim[:, 0] - 1e-12) and np.all(res.q <= lim[:, 1] + 1e-12)
        check = mujoco.MjData(model)
        check.qpos[:] = data.qpos
        check.qpos[so100.joint_qpos_addresses(model, so100.ARM_JOINT_NAMES)] = res.q
        mujoco.mj_kinematics(model, check)
        assert np.linalg.norm(check.site("tcp").xpos - target) < 2e-3
    np.testing.assert_array_equal(data.qpos, qpos_before)  # caller's data untouched


def test_position_only_higher_targets(pick_place, task):
    model, data = pick_place
    h = task["table_height_m"]
    for target in ([0.12, 0.0, h + 0.15], [0.2, -0.1, h + 0.1], [0.05, 0.2, h + 0.12]):
        res = ik.solve_ik(model, data, np.array(target))
        assert res.converged and res.pos_error_m < 2e-3


def test_unreachable_target_reports_failure(pick_place):
    model, data = pick_place
    res = ik.solve_ik(model, data, np.array([1.0, 0.0, 1.0]), max_iters=50)
    assert not res.converged and res.pos_error_m > 0.3
    lim = so100.joint_limits(model)[:5]
    assert np.all(res.q >= lim[:, 0]) and np.all(res.q <= lim[:, 1])


def test_bad_target_raises(pick_place):
    model, data = pick_place
    with pytest.raises(ValueError, match="target_pos_m"):
        ik.solve_ik(model, data, np.array([0.1, np.nan, 0.8]))
    with pytest.raises(ValueError, match="target_rot"):
        ik.solve_ik(model, data, np.array([0.1, 0.0, 0.8]), np.eye(2))


def test_downward_rotation_is_proper():
    for yaw in (-2.0, 0.0, 0.7):
        r = ik.downward_rotation(yaw)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(r[:, 0], [0, 0, -1])
