"""The base evla-sim env: SO100 arm, tabletop scene, wrist DAVIS346, scene illuminance.

A task subclasses :class:`TabletopEnv` and provides the scene (:meth:`_build_model`), the
initial-state sampler (:meth:`_sample_episode`, :meth:`_apply_episode`) and
:meth:`evaluate`, the single source of stages, score and success.

One control step (30 Hz): the action's joint targets are held for 17 physics steps of
1/510 s (the servos are MuJoCo position actuators); the physics states are recorded; the wrist
camera renders some of them (adaptive: see :class:`~evla_sim.sim.camera.RenderSchedule`); the
DAVIS346 turns that one radiance stream into the step's events and the APS frame that ends at
the step's time. Rendering reads the recorded states on its own `MjData`, so it never changes
the physics.

Time base: step k ends at t_k = round(k * 1e6 / 30) microseconds after the reset (integer
microseconds for the sensor, float seconds elsewhere).
"""

from __future__ import annotations

from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from evla_sim.envs.kwargs import bool_arg, int_arg, sensor_config
from evla_sim.envs.spaces import EventArray, EventSpace
from evla_sim.events.types import empty_events
from evla_sim.robot import CONTROL_HZ, step_time_us
from evla_sim.sensors import Davis346
from evla_sim.sim import so100
from evla_sim.sim.camera import RenderSchedule, WristCamera, rotation_angle_rad
from evla_sim.sim.timing import PHYSICS_DT_S, SUBSTEPS_PER_CONTROL  # SUBSTEPS_PER_CONTROL re-exported
from evla_sim.values import finite_number

SETTLE_STEPS = 100
"""Physics steps run at reset with the arm held at its initial pose (0.2 s)."""


def render_substeps(n_renders: int) -> list[int]:
    """Which of a control step's physics substeps (1-based) the step's ``n_renders`` renders show:
    evenly spread, the last one always the step's end."""
    return [round((i + 1) * SUBSTEPS_PER_CONTROL / n_renders) for i in range(n_renders)]


class TabletopEnv(gym.Env):
    """Base class of the EVLA/* envs; see the task classes for the published spec.

    Arguments are checked when the env is made: a wrong type or value (a string for a bool,
    NaN, a bool for a number, ...) raises ValueError naming the argument and the value.

    Lifecycle: ``reset()`` starts an episode and must come before the first ``step()``. After
    ``close()`` the env is finished: ``step()`` and ``reset()`` raise RuntimeError (make a new
    env instead), while ``close()`` may be called again. ``step()`` before ``reset()`` (or
    after a ``reset()`` that raised) raises RuntimeError too.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array", "human"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        lux: float = 200.0,
        exposure_s: float = 0.010,
        width: int = 346,
        height: int = 260,
        bayer: bool = True,
        aps_noise: bool = True,
        dvs_noise: bool = True,
        device_seed: int = 346,
        sensor_overrides: dict | None = None,
        min_renders_per_step: int = 1,
        max_renders_per_step: int = 8,
        px_per_render: float = 2.0,
        random_arm_pose: bool = False,
        render_mode: str | None = None,
    ):
        lux = finite_number("lux", lux, positive=False)
        exposure_s = finite_number("exposure_s", exposure_s, positive=True)  # ApsConfig checks <= 1 s
        width, height = int_arg("width", width, 1), int_arg("height", height, 1)
        bayer, aps_noise, dvs_noise = (
            bool_arg(n, v) for n, v in (("bayer", bayer), ("aps_noise", aps_noise), ("dvs_noise", dvs_noise))
        )
        device_seed = int_arg("device_seed", device_seed, 0)
        min_renders_per_step = int_arg("min_renders_per_step", min_renders_per_step, 1)
        max_renders_per_step = int_arg("max_renders_per_step", max_renders_per_step, 1)
        px_per_render = finite_number("px_per_render", px_per_render, positive=True)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}; got {render_mode!r}")
        self.lux = lux
        self.render_mode = render_mode
        self._window = None  # "human": made now, so a missing pygame is an error at make time
        if render_mode == "human":
            from evla_sim.envs.window import HumanWindow

            self._window = HumanWindow(width, height, CONTROL_HZ, type(self).__name__)
        self.random_arm_pose = bool_arg("random_arm_pose", random_arm_pose)
        self.sensor_config = sensor_config(
            width, height, exposure_s, bayer, aps_noise, dvs_noise, device_seed, sensor_overrides
        )
        self.schedule = RenderSchedule(min_renders_per_step, max_renders_per_step, px_per_render)
        self._closed = False
        self._episode_started = False  # the last reset() completed

        self.model = self._build_model()
        self.model.opt.timestep = PHYSICS_DT_S
        offscreen = self.model.vis.global_
        if width > offscreen.offwidth or height > offscreen.offheight:
            raise ValueError(
                f"width x height must fit the model's offscreen framebuffer ({offscreen.offwidth}x"
                f"{offscreen.offheight}); got {width}x{height}"
            )
        self.data = mujoco.MjData(self.model)
        self._qadr = so100.joint_qpos_addresses(self.model)
        self._act = so100.actuator_ids(self.model)
        self._limits = so100.joint_limits(self.model)
        self._free_bodies = [
            self.model.jnt_bodyid[j]
            for j in range(self.model.njnt)
            if self.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
        ]
        self.camera = WristCamera(self.model, so100.WRIST_CAMERA, width, height)
        self.sensor: Davis346 | None = None  # built at the first reset (it owns episode state)
        self._sensor_thread: ThreadPoolExecutor | None = None  # created at the first step
        self._qpos_trace = np.zeros((SUBSTEPS_PER_CONTROL, self.model.nq))

        low = so100.radians_to_lerobot(self._limits[:, 0], self._limits)
        high = so100.radians_to_lerobot(self._limits[:, 1], self._limits)
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
                "events": EventSpace(width, height),
                "state": gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32),
            }
        )
        self.task = ""
        self._step = 0
        self._image: np.ndarray | None = None
        self._stages: dict[str, bool] = {}

    # --- task hooks ------------------------------------------------------------------------
    def _build_model(self) -> mujoco.MjModel:
        raise NotImplementedError

    def _sample_episode(self, rng: np.random.Generator, options: dict) -> dict:
        """A JSON-like description of the episode's initial state (objects, colours, ...)."""
        raise NotImplementedError

    def _apply_episode(self, episode: dict) -> None:
        """Write the episode's initial object state into ``self.data`` (after the home reset)."""
        raise NotImplementedError

    def _reached_stages(self) -> dict[str, bool]:
        """Which stages the current physics state satisfies (before making them sticky)."""
        raise NotImplementedError

    stage_scores: dict[str, float]
    """Credit of each stage (they sum to 1); a task sets it before ``TabletopEnv.__init__``."""

    def evaluate(self) -> dict[str, Any]:
        """Stages (a stage once reached stays reached), partial-credit score, success."""
        now = self._reached_stages()
        for name, reached in now.items():
            self._stages[name] = self._stages.get(name, False) or bool(reached)
        stages = dict(self._stages)
        score = float(sum(self.stage_scores[name] for name, done in stages.items() if done))
        return {"stages": stages, "score": score, "is_success": bool(all(stages.values()))}

    # --- gymnasium API ---------------------------------------------------------------------
    @property
    def time_us(self) -> int:
        """Sensor time of the current step: microseconds since the reset."""
        return step_time_us(self._step)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._check_open()
        self._episode_started = False
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"options must be None or a dict; got {options!r}")
        options = dict(options or {})
        random_pose = self.random_arm_pose
        if "random_arm_pose" in options:
            random_pose = bool_arg("options['random_arm_pose']", options["random_arm_pose"])
        super().reset(seed=seed)
        episode = self._sample_episode(self.np_random, options)
        mujoco.mj_resetDataKeyframe(self.model, self.data, self.model.key(so100.HOME_KEY).id)
        self._apply_episode(episode)
        if random_pose:
            from evla_sim.sim.poses import sample_arm_pose

            q = sample_arm_pose(self.model, self.np_random)
            self.data.qpos[self._qadr] = q
            self.data.ctrl[self._act] = q
        episode["arm_qpos_rad"] = self.data.qpos[self._qadr].tolist()
        self._settle()
        self.episode = episode
        self._step = 0
        self._stages = {name: False for name in self.stage_scores}

        sensor_rng = self.np_random.spawn(1)[0]
        if self.sensor is None:
            self.sensor = Davis346(self.sensor_config, sensor_rng)
        else:
            self.sensor.reset(sensor_rng)
        qpos = self.data.qpos.copy()
        self._cam_pose = self.camera.pose(qpos)
        self._body_pos = self.data.xpos[self._free_bodies].copy()
        self._last_render = self.camera.render_uint8(qpos)
        reading = self.sensor.feed(self._last_render, 0, self.lux, radiance_per_dn=self.camera.radiance_per_dn)
        self._image = reading.frames[-1].image
        result = self.evaluate()
        obs = self._observation(empty_events())
        self._episode_started = True
        if self._window is not None:
            self._window.show(self._last_render)
        return obs, self._info(result, renders=1, n_events=0)

    def step(self, action):
        self._check_open()
        if not self._episode_started:
            raise RuntimeError(f"call reset() before step(): {type(self).__name__} has no episode to step")
        action = self._check_action(action)
        self.data.ctrl[self._act] = so100.lerobot_to_radians(action.astype(np.float64), self._limits)
        score_before = sum(self.stage_scores[n] for n, done in self._stages.items() if done)
        for i in range(SUBSTEPS_PER_CONTROL):
            mujoco.mj_step(self.model, self.data)
            self._qpos_trace[i] = self.data.qpos
        t_prev, self._step = self.time_us, self._step + 1
        events, renders = self._sense(t_prev, self.time_us)
        result = self.evaluate()
        reward = result["score"] - score_before
        obs = self._observation(events)
        if self._window is not None:
            self._window.show(self._last_render)
        return obs, reward, result["is_success"], False, self._info(result, renders, events.size)

    def render(self):
        """The last wrist-camera render as (H, W, 3) uint8, before the sensor (for videos);
        None for ``render_mode="human"``, whose window ``reset()`` and ``step()`` redraw
        (:mod:`evla_sim.envs.window`), and for no render mode."""
        if self.render_mode == "rgb_array":
            return None if self._image is None else self._last_render.copy()
        return None

    def close(self):
        """Release the renderer and the sensor thread; the env cannot be used afterwards."""
        self._closed = True
        if self._sensor_thread is not None:
            self._sensor_thread.shutdown(wait=True)
            self._sensor_thread = None
        if self.sensor is not None:
            self.sensor.close()
        self.camera.close()
        if self._window is not None:
            self._window.close()
        super().close()

    # --- internals -------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"the env is closed: {type(self).__name__}.close() was called; make a new env")

    def _settle(self) -> None:
        """Bring the arm to rest under its servo targets (``ctrl``) before the episode starts.

        The pose is first moved to the servos' static equilibrium (target minus the gravity sag
        ``qfrc_bias / kp``), then the physics runs for ``SETTLE_STEPS`` with the targets held.
        Without the first part the arm creeps towards that equilibrium for seconds (MuJoCo's
        frictionloss is a soft constraint), and a still camera would still see events.
        """
        dofs = so100.joint_dof_addresses(self.model)
        kp = self.model.actuator_gainprm[self._act, 0]
        for _ in range(4):
            mujoco.mj_forward(self.model, self.data)
            self.data.qpos[self._qadr] = self.data.ctrl[self._act] - self.data.qfrc_bias[dofs] / kp
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)
        for _ in range(SETTLE_STEPS):
            mujoco.mj_step(self.model, self.data)

    def _check_action(self, action) -> np.ndarray:
        """The action as float64 joint targets, clipped to the limits; ValueError unless it is 6
        finite real numbers (ints or floats: no bools, complex numbers, strings or objects,
        which ``np.asarray(..., dtype=float)`` would convert silently)."""
        try:
            a = np.asarray(action)
        except (ValueError, TypeError) as e:  # ragged nesting, an unconvertible object
            raise ValueError(f"action must be 6 real numbers; got {action!r}") from e
        if a.dtype.kind not in "iuf":
            raise ValueError(f"action must be real numbers (ints or floats); got dtype {a.dtype}: {action!r}")
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,) (joint targets in LeRobot SO100 units); got {a.shape}")
        if isinstance(action, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in action):
            raise ValueError(f"action must be real numbers (ints or floats), not bools; got {action!r}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite; got {a.tolist()}")
        # documented: targets beyond the joint limits are clipped to them
        return np.clip(a, self.action_space.low, self.action_space.high)

    def _motion_px(self, qpos: np.ndarray) -> float:
        """Image motion over the step (pixels at the reference depth): camera rotation and
        translation plus the largest free-body displacement."""
        pos, mat = self.camera.pose(qpos)
        prev_pos, prev_mat = self._cam_pose
        self._cam_pose = (pos, mat)
        body_pos = self.data.xpos[self._free_bodies]
        moved = float(np.max(np.linalg.norm(body_pos - self._body_pos, axis=1))) if len(self._free_bodies) else 0.0
        self._body_pos = body_pos.copy()
        depth = self.schedule.depth_ref_m
        shift = rotation_angle_rad(prev_mat, mat) + (np.linalg.norm(pos - prev_pos) + moved) / depth
        return self.camera.focal_px * shift

    def _sense(self, t_prev: int, t_now: int) -> tuple[np.ndarray, int]:
        """Render the step's sub-frames and feed them to the sensor, in order.

        The sensor works on a render in a helper thread while the next render is drawn
        (MuJoCo's renderer releases the GIL), so on two cores its cost hides behind rendering.
        Only that thread touches the sensor during the step, one render at a time, in time
        order: the output is the same as feeding sequentially.
        """
        n = self.schedule.renders(self._motion_px(self.data.qpos))
        substeps = render_substeps(n)
        if self._sensor_thread is None:
            self._sensor_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="evla-sensor")
        pending = []
        for s in substeps:
            t = t_prev + round((t_now - t_prev) * s / SUBSTEPS_PER_CONTROL)
            image = self.camera.render_uint8(self._qpos_trace[s - 1])  # a new array
            if pending:
                pending[-1].result()  # keep the feeds strictly ordered
            # uint8: value x radiance_per_dn is relative radiance (see evla_sim.sim.camera)
            pending.append(
                self._sensor_thread.submit(
                    self.sensor.feed, image, t, self.lux, radiance_per_dn=self.camera.radiance_per_dn
                )
            )
        self._last_render = image
        events = []
        for future in pending:
            reading = future.result()
            if reading.events.size:
                events.append(reading.events)
            if reading.frames:
                self._image = reading.frames[-1].image
        return (np.concatenate(events) if events else empty_events()), n

    def _observation(self, events: np.ndarray) -> dict:
        state = so100.radians_to_lerobot(self.data.qpos[self._qadr], self._limits).astype(np.float32)
        low, high = self.observation_space["state"].low, self.observation_space["state"].high
        return {
            "image": self._image.copy(),
            "events": events.view(EventArray),
            "state": np.clip(state, low, high),
        }

    def _info(self, result: dict, renders: int, n_events: int) -> dict:
        return {
            "is_success": result["is_success"],
            "score": result["score"],
            "stages": result["stages"],
            "t_us": self.time_us,
            "renders": renders,
            "n_events": n_events,
            "lux": self.lux,
        }
