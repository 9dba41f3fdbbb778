"""Task-stage predicates on the physics state (pure functions of model and data).

They feed a task's `evaluate()`: e.g. Pick-Place "picked" = `cube_lifted` and
`cube_between_fingers`; "placed" = `cube_in_cup`; Stacking "stacked" = `cube_on_cube` held
for 0.5 s (the timer lives in the env). Nothing here changes `data`.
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


def touching_bodies(model: mujoco.MjModel, data: mujoco.MjData, body_a: str, body_b: str) -> bool:
    """Whether any geom of `body_a` is in contact with any geom of `body_b`."""
    a, b = model.body(body_a).id, model.body(body_b).id
    b1, b2, _, _ = _contact_bodies(model, data)
    return bool(np.any(((b1 == a) & (b2 == b)) | ((b1 == b) & (b2 == a))))


def _linear_speed_m_s(model: mujoco.MjModel, data: mujoco.MjData, body: str) -> float:
    jnt = model.body(body).jntadr[0]
    if jnt < 0:
        return 0.0
    dof = model.jnt_dofadr[jnt]
    return float(np.linalg.norm(data.qvel[dof : dof + 3]))


def cube_on_cube(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    top: str,
    bottom: str,
    max_offset_m: float | None = None,
    height_tol_m: float = 0.004,
    max_speed_m_s: float = 0.05,
) -> bool:
    """Whether cube `top` rests on cube `bottom`, released, with `bottom` free of the arm too.

    Resting on: `top` touches `bottom`; its centre is at most `max_offset_m` (default: half the
    bottom cube's edge) from the bottom cube's centre horizontally and one half-edge each above
    it within `height_tol_m` (so it lies flat, not tilted against it); its linear speed is at
    most `max_speed_m_s`. Released: no part of the arm touches either cube. Lengths in m.
    """
    half_top, half_bottom = cube_half_size_m(model, top), cube_half_size_m(model, bottom)
    if max_offset_m is None:
        max_offset_m = half_bottom
    p_top, p_bottom = data.body(top).xpos, data.body(bottom).xpos
    if np.hypot(*(p_top[:2] - p_bottom[:2])) > max_offset_m:
        return False
    if abs(p_top[2] - p_bottom[2] - (half_top + half_bottom)) > height_tol_m:
        return False
    return (
        touching_bodies(model, data, top, bottom)
        and _linear_speed_m_s(model, data, top) <= max_speed_m_s
        and not touching_robot(model, data, top)
        and not touching_robot(model, data, bottom)
    )


def cube_in_any_cup(model: mujoco.MjModel, data: mujoco.MjData, cube: str, cups, max_speed_m_s: float = 0.05) -> bool:
    """Whether the cube rests (released) inside any of the cups named in `cups`."""
    return any(cube_in_cup(model, data, cube, cup, max_speed_m_s) for cup in cups)
