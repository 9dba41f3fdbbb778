"""MuJoCo side of evla-sim: the SO100 model, tabletop scenes, IK, stage predicates, poses.

Modules:
    paths   -- `asset_path`, `task_path`: the data folders (source checkout or installed).
    so100   -- joint names, limits from the model, LeRobot unit conversion, element names.
    scene   -- `build_scene(cubes, cups)` composes arm + table + objects with `MjSpec`.
    ik      -- damped-least-squares IK for the `tcp` site.
    stages  -- `cube_lifted`, `cube_between_fingers`, `cube_in_cup` (feed `evaluate()`).
    poses   -- `sample_arm_pose`: random collision-free arm poses near home.
No rendering happens here; nothing touches `MUJOCO_GL`.
"""

from evla_sim.sim.paths import asset_path, task_path
from evla_sim.sim.so100 import (
    ARM_JOINT_NAMES,
    JOINT_NAMES,
    joint_limits,
    lerobot_to_radians,
    radians_to_lerobot,
)

__all__ = [
    "ARM_JOINT_NAMES",
    "JOINT_NAMES",
    "asset_path",
    "joint_limits",
    "lerobot_to_radians",
    "radians_to_lerobot",
    "task_path",
]
