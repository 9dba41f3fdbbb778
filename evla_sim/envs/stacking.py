"""EVLA/Stacking-v0: stack the red cube on the green cube."""

from __future__ import annotations

from evla_sim.envs.spec_env import TaskSpecEnv
from evla_sim.robot import CONTROL_HZ
from evla_sim.sim import stages


class StackingEnv(TaskSpecEnv):
    """## Description
    The SO100 arm must pick up the red cube and stack it on the green cube (both 2.25 cm,
    15 g), seeing the scene only through a wrist-mounted simulated DAVIS346 (346x260,
    horizontal field of view 110 degrees) under a scene illuminance of ``lux``. The held cube
    occludes much of the wrist camera's view just when precise placement matters. This is the
    paper's Stacking task (E-VLA, Sec. 5); the task spec is ``tasks/stacking.json``.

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
    "Stack the red cube on the green cube."

    ## Rewards and evaluation
    ``evaluate()`` is the single source of the stages: ``picked`` (the red cube is at least
    2 cm above the table while touching both finger pads) and ``stacked`` (the red cube rests
    on the green cube: centres at most 1.125 cm apart horizontally, lying flat within 4 mm,
    touching, slower than 5 cm/s, no part of the arm touching either cube, continuously for
    0.5 s; reaching it implies ``picked``). Partial credit 0.5 + 0.5; a reached stage stays
    reached, so a stack that topples keeps the pick credit but earns ``stacked`` only if it had
    stood for 0.5 s. The 0.5 s timer is env state, cleared by reset. ``info["score"]`` is the
    credit so far, ``info["is_success"]`` whether every stage was reached, ``info["stages"]``
    the flags; the reward is the credit gained at this step.

    ## Starting state
    The arm at its ``home`` pose (or, with ``random_arm_pose=True`` or
    ``options={"random_arm_pose": True}``, a random collision-free pose near it), settled for
    0.2 s. The two cubes at uniformly random positions in the spawn region, at least 7 cm
    apart, with random yaws; their two positions are swapped with probability 1/2
    (``env.unwrapped.episode["swapped"]``). With ``options={"config": i}`` (i in 0..9), fixed
    evaluation configuration i of the task spec: configurations 2k and 2k+1 share layout k with
    the cubes swapped. The sensor's noise generator is a child of the env's ``np_random``; reset
    restores the whole physics and sensor state.

    ## Episode end
    Terminated on success; truncated after 60 s (1800 steps, ``max_episode_steps``).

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

    spec_file = "stacking.json"

    def __init__(self, **kwargs):
        self._on_since_step: int | None = None
        super().__init__(**kwargs)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._on_since_step = None  # the "still there 0.5 s later" timer
        return super().reset(seed=seed, options=options)

    def _reached_stages(self) -> dict[str, bool]:
        s = self.task_spec
        pick, stack = s.stage("picked").params, s.stage("stacked").params
        on = stages.cube_on_cube(
            self.model,
            self.data,
            stack["object"],
            stack["on"],
            max_offset_m=float(stack["max_offset_m"]),
            height_tol_m=float(stack["height_tol_m"]),
            max_speed_m_s=float(stack["max_speed_m_s"]),
        )
        if not on:
            self._on_since_step = None
        elif self._on_since_step is None:
            self._on_since_step = self._step
        stacked = on and (self._step - self._on_since_step) / CONTROL_HZ >= float(stack["hold_s"]) - 1e-9
        picked = stacked or self._lifted_and_held(pick["object"], float(pick["min_lift_m"]))
        return {"picked": picked, "stacked": stacked}
