"""Random initial arm poses near `home` (for recovery episodes and initial-state diversity)."""

from __future__ import annotations

import mujoco
import numpy as np

from evla_sim.sim import so100

DEFAULT_SPREAD_RAD = (0.5, 0.25, 0.25, 0.35, 0.6, 0.3)
"""Half-width of the uniform perturbation around home, per joint (rad), `JOINT_NAMES` order."""


def arm_in_collision(model: mujoco.MjModel, data: mujoco.MjData) -> bool:
    """Whether any arm geom touches anything (another arm link, the table, an object).

    Needs contacts computed for the current qpos (`mj_forward` or `mj_collision`).
    """
    root = model.body(so100.ROBOT_ROOT_BODY).id
    robot = model.body_rootid == root
    n = data.ncon
    b1 = model.geom_bodyid[data.contact.geom1[:n]]
    b2 = model.geom_bodyid[data.contact.geom2[:n]]
    # The base plate resting on the table is not a collision.
    base = model.body(so100.ROBOT_ROOT_BODY).id
    hits = (robot[b1] | robot[b2]) & (b1 != base) & (b2 != base)
    return bool(np.any(hits & (data.contact.dist[:n] < 0)))


def sample_arm_pose(
    model: mujoco.MjModel,
    rng: np.random.Generator,
    spread_rad: tuple[float, ...] = DEFAULT_SPREAD_RAD,
    min_tcp_height_m: float = 0.05,
    max_tries: int = 200,
) -> np.ndarray:
    """A collision-free joint configuration (rad, `JOINT_NAMES` order) near the home pose.

    Each joint is drawn uniformly within `spread_rad` of home (clipped to its range); draws
    are rejected while any arm geom (other than the base) is in penetrating contact or the
    tcp is lower than `min_tcp_height_m` above the table top (the `table_top` geom's top face,
    or the robot base if there is no table). All draws come from `rng`.

    Raises:
        ValueError: for a bad `spread_rad` length or negative values.
        RuntimeError: if no valid pose is found in `max_tries` draws.
    """
    spread = np.asarray(spread_rad, dtype=np.float64)
    if spread.shape != (6,) or np.any(spread < 0):
        raise ValueError(f"spread_rad must be 6 non-negative values, got {spread_rad!r}")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(so100.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    if "table_top" in [model.geom(i).name for i in range(model.ngeom)]:
        floor_z = data.geom("table_top").xpos[2] + model.geom("table_top").size[2]
    else:
        floor_z = data.body(so100.ROBOT_ROOT_BODY).xpos[2]
    qadr = so100.joint_qpos_addresses(model)
    home = data.qpos[qadr].copy()
    limits = so100.joint_limits(model)
    for _ in range(max_tries):
        q = np.clip(home + rng.uniform(-spread, spread), limits[:, 0], limits[:, 1])
        data.qpos[qadr] = q
        mujoco.mj_forward(model, data)
        if data.site(so100.TCP_SITE).xpos[2] - floor_z < min_tcp_height_m:
            continue
        if arm_in_collision(model, data):
            continue
        return q
    raise RuntimeError(f"no collision-free arm pose found in {max_tries} draws")
