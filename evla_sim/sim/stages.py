"""Task-stage predicates on the physics state (pure functions of model and data).

They feed a task's `evaluate()`: e.g. Pick-Place "picked" = `cube_lifted` and
`cube_between_fingers`; "placed" = `cube_in_cup`. Nothing here changes `data`.
Lengths in metres, speeds in m/s, world frame.
"""

from __future__ import annotations

import mujoco
import numpy as np

from evla_sim.sim import so100


def _cube_geom(model: mujoco.MjModel, cube: str) -> int:
    body = model.body(cube)
    if body.geomnum[0] < 1:
        raise ValueError(f"body {cube!r} has no geom")
    return int(body.geomadr[0])


def cube_half_size_m(model: mujoco.MjModel, cube: str) -> float:
    """Half the edge length of the cube body's (first) box geom (m)."""
    return float(model.geom_size[_cube_geom(model, cube), 2])


def _contact_bodies(model: mujoco.MjModel, data: mujoco.MjData):
    """(body1, body2, geom1, geom2) for each active contact."""
    n = data.ncon
    g1 = data.contact.geom1[:n]
    g2 = data.contact.geom2[:n]
    return model.geom_bodyid[g1], model.geom_bodyid[g2], g1, g2


def touching_geom(model: mujoco.MjModel, data: mujoco.MjData, body: str, geom: str) -> bool:
    """Whether any geom of `body` is in contact with the geom named `geom`."""
    b = model.body(body).id
    g = model.geom(geom).id
    b1, b2, g1, g2 = _contact_bodies(model, data)
    return bool(np.any(((b1 == b) & (g2 == g)) | ((b2 == b) & (g1 == g))))


def touching_robot(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> bool:
    """Whether any geom of `body` touches any geom of the SO100 arm."""
    b = model.body(body).id
    root = model.body(so100.ROBOT_ROOT_BODY).id
    robot = model.body_rootid == root
    b1, b2, _, _ = _contact_bodies(model, data)
    return bool(np.any(((b1 == b) & robot[b2]) | ((b2 == b) & robot[b1])))


def cube_lifted(
    data: mujoco.MjData,
    cube: str,
    table_height_m: float,
    min_lift_m: float = 0.02,
    half_size_m: float | None = None,
) -> bool:
    """Whether the cube's centre is at least `min_lift_m` above its resting height on the table.

    Args:
        data: physics state (its `model` gives the cube size unless `half_size_m` is given).
        cube: cube body name.
        table_height_m: table top height (m).
        min_lift_m: required lift of the cube above resting on the table (m).
        half_size_m: half the cube's edge (m); default: read from the model.
    """
    if half_size_m is None:
        half_size_m = cube_half_size_m(data.model, cube)
    return bool(data.body(cube).xpos[2] - (table_height_m + half_size_m) >= min_lift_m)


def cube_between_fingers(model: mujoco.MjModel, data: mujoco.MjData, cube: str) -> bool:
    """Whether the cube touches both finger pads (`fixed_pad` and `moving_pad`)."""
    return touching_geom(model, data, cube, so100.FIXED_PAD_GEOM) and touching_geom(
        model, data, cube, so100.MOVING_PAD_GEOM
    )


def cube_in_cup(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    cube: str,
    cup: str,
    max_speed_m_s: float = 0.05,
) -> bool:
    """Whether the cube rests inside the cup and no part of the arm touches it.

    Inside: the cube centre lies in the cup's `<cup>_inner` cylinder site (radially within the
    inner radius, vertically between the cup floor and rim). Resting: its linear speed is below
    `max_speed_m_s`.
    """
    site = model.site(f"{cup}_inner")
    radius, half_h = float(site.size[0]), float(site.size[1])
    centre = data.site(f"{cup}_inner").xpos
    p = data.body(cube).xpos
    inside = np.hypot(*(p[:2] - centre[:2])) <= radius and abs(p[2] - centre[2]) <= half_h
    if not inside:
        return False
    jnt = model.body(cube).jntadr[0]
    speed = 0.0
    if jnt >= 0:
        dof = model.jnt_dofadr[jnt]
        speed = float(np.linalg.norm(data.qvel[dof : dof + 3]))
    return speed <= max_speed_m_s and not touching_robot(model, data, cube)
