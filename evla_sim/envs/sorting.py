"""EVLA/Sorting-v0: put a red and a green cube each into its own cup."""

from __future__ import annotations

from evla_sim.envs.spec_env import TaskSpecEnv
from evla_sim.sim import stages


class SortingEnv(TaskSpecEnv):
    """## Description
    The SO100 arm must sort two cubes (2.25 cm, 15 g) into two cups: the red cube into the left
    cup (on the robot's left, +y) and the green cube into the right cup (-y), seeing the scene
    only through a wrist-mounted simulated DAVIS346 (346x260, horizontal field of view 110
    degrees) under a scene illuminance of ``lux``. Events carry no colour, so this task tests
    colour discrimination from the APS frames. This is the paper's Sorting task (E-VLA,
    Sec. 5); the task spec is ``tasks/sorting.json``.

    ## Action space
    ``Box(6,)`` float32: absolute joint targets in LeRobot SO100 units, base to tip
    (shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll in degrees about the middle
    of each joint's range; gripper 0 = closed .. 100 = open), applied at 30 Hz by position
    servos. Targets outside the joint limits (the Box bounds) are clipped to them; NaN, inf,
    anything but real numbers (strings, bools, complex numbers) or a wrong shape raise ValueError.

    ## Observation space
    ``Dict``:
    - ``image``: (260, 346, 3) uint8, the APS frame whose exposure (``exposure_s``) ends at this
      step (RGB, demosaiced when ``bayer=True``);
    - ``events``: the DVS events of this control step, a 1-D structured array of
      ``evla_sim.events.EVENT_DTYPE`` (x, y: pixels; t: int64 microseconds since reset; p: +-1),
      sorted by time (:class:`~evla_sim.envs.spaces.EventSpace`);
    - ``state``: float32 (6,), the joint positions in the action's units (clipped to the limits).
    The instruction is ``env.unwrapped.task``:
    "Put the red cube in the left cup and the green cube in the right cup."

    ## Rewards and evaluation
    ``evaluate()`` is the single source of the stages, two per cube: ``red_picked`` /
    ``green_picked`` (the cube is at least 2 cm above the table while touching both finger pads,
    or rests in either cup) and ``red_placed`` / ``green_placed`` (the cube rests inside its own
    cup, released: no part of the arm touches it). Partial credit 0.25 each; a cube in the wrong
    cup earns its pick only; a reached stage stays reached (a cube dropped after its pick keeps
    the pick credit). ``info["score"]`` is the credit so far, ``info["is_success"]`` whether
    every stage was reached (both cubes in their own cups), ``info["stages"]`` the flags; the
    reward is the credit gained at this step.

    ## Starting state
    The arm at its ``home`` pose (or, with ``random_arm_pose=True`` or
    ``options={"random_arm_pose": True}``, a random collision-free pose near it), settled for
    0.2 s. The two cubes at uniformly random positions in the spawn region, at least 6.5 cm
    apart, with random yaws; their two positions are swapped with probability 1/2
    (``env.unwrapped.episode["swapped"]``). With ``options={"config": i}`` (i in 0..9), fixed
    evaluation configuration i of the task spec: configurations 2k and 2k+1 share layout k with
    the cubes swapped. The sensor's noise generator is a child of the env's ``np_random``; reset
    restores the whole physics and sensor state.

    ## Episode end
    Terminated on success; truncated after 90 s (2700 steps, ``max_episode_steps``).

    ## Arguments
    ``lux`` (scene illuminance, default 200), ``exposure_s`` (APS exposure, 0.010; at most 1 s),
    ``width``/``height`` (346/260, at most 640/480: render and sensor size), ``bayer`` (True:
    the colour DAVIS346's RGGB filter), ``aps_noise``/``dvs_noise`` (True), ``device_seed`` (346:
    threshold mismatch, PRNU, DSNU), ``sensor_overrides`` ({"aps": {...}, "dvs": {...}} of
    ApsConfig/DvsConfig fields), ``min_renders_per_step``/``max_renders_per_step``/
    ``px_per_render`` (1/8/2.0: the adaptive render rate), ``random_arm_pose`` (False),
    ``render_mode`` (None, "rgb_array" or "human": a pygame window, the ``human`` extra).
    A bad value raises ValueError naming it; the switches take only True or False (a string such
    as "no" is an error, not True).

    ## Version history
    - v0: initial release.
    """

    spec_file = "sorting.json"

    def _reached_stages(self) -> dict[str, bool]:
        s = self.task_spec
        cups = [c.name for c in s.cups]
        reached = {}
        for stage in s.stages:
            cube = stage.params["object"]
            if "cup" in stage.params:  # placed: in its own cup
                reached[stage.name] = stages.cube_in_cup(self.model, self.data, cube, stage.params["cup"])
            else:  # picked: lifted and held, or resting in any cup
                reached[stage.name] = stages.cube_in_any_cup(self.model, self.data, cube, cups) or (
                    self._lifted_and_held(cube, float(stage.params["min_lift_m"]))
                )
        return reached
