"""The real SO100 + wrist DAVIS346 as a Gymnasium env with the sim envs' interface.

Observation and action spaces are those of the EVLA/* envs (:class:`evla_sim.envs.tabletop.
TabletopEnv`): ``{"image": (260, 346, 3) uint8 APS frame, "events": the step's DVS events
(:data:`~evla_sim.events.EVENT_DTYPE`, ``t`` in microseconds since the reset), "state": float32
(6,) measured joints}``, and actions of six absolute joint targets, both in LeRobot's SO100 units
(arm joints in degrees about mid-range, gripper 0-100; :mod:`evla_sim.robot`), clipped to the
sim's joint limits as the sim clips them. ``unwrapped.sensor_config`` (width, height, bayer,
exposure_s) and ``time_us`` serve the one rollout loop (:func:`evla_sim.rollout.run_episode`)
and the policies exactly as in the sim, so a policy runs unchanged.

One step (30 Hz, :data:`evla_sim.robot.CONTROL_HZ`): send the targets (LeRobot clips each to
``max_relative_target`` from the present position), wait for the camera to reach the step's
end ``t_k = round(k * 1e6 / 30)`` us, return the events of ``(t_{k-1}, t_k]``, the newest APS
frame and the measured joints. ``info`` carries ``t_us``, ``is_success`` (always False: a real
scene has no success detector), ``score`` 0, ``stages`` {}, ``n_events``, ``sent_action`` (what
reached the servos, None at the reset) and ``wall_time_s``.

Safety: the arm's torque is released on ``close()``, on any exception inside ``reset``/``step``
(Ctrl-C, i.e. KeyboardInterrupt, included) and when the camera stream drops
(:class:`~evla_sim.real.camera.CameraStreamError`). Use the env as a context manager, or call
``close()`` in a ``finally``, so that a Ctrl-C between steps releases it too.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from evla_sim.envs.spaces import EventArray, EventSpace
from evla_sim.events.types import empty_events, validate_events
from evla_sim.real.arm import So100Arm
from evla_sim.real.camera import CameraStreamError, EventCameraSource
from evla_sim.robot import CONTROL_HZ, step_time_us


def sim_joint_bounds() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float32 (6,) of the sim's action and state spaces, LeRobot SO100 units."""
    from evla_sim.sim import so100

    limits = so100.joint_limits()
    low = so100.radians_to_lerobot(limits[:, 0], limits).astype(np.float32)
    high = so100.radians_to_lerobot(limits[:, 1], limits).astype(np.float32)
    return low, high


class RealSo100Env(gym.Env):
    """The real arm and camera behind the EVLA/* interface (see the module docstring).

    Args:
        arm: the :class:`~evla_sim.real.arm.So100Arm` (connected at the first reset).
        camera: an :class:`~evla_sim.real.camera.EventCameraSource` (live DAVIS346 or an AEDAT4
            replay), started at the first reset.
        task: the language instruction given to the policy (``env.unwrapped.task``).
        max_episode_steps: truncate after this many steps (None: never; stop with Ctrl-C).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        arm: So100Arm,
        camera: EventCameraSource,
        task: str = "",
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
    ):
        if not isinstance(task, str):
            raise ValueError(f"task must be a string (the instruction); got {task!r}")
        if max_episode_steps is not None and (
            isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be None or an integer >= 1; got {max_episode_steps!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}; got {render_mode!r}")
        self.arm, self.camera, self.task = arm, camera, task
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        camera.start()
        self.sensor_config = camera.info
        width, height = self.sensor_config.width, self.sensor_config.height
        low, high = sim_joint_bounds()
        self.action_space = gym.spaces.Box(low, high, dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "image": gym.spaces.Box(0, 255, (height, width, 3), np.uint8),
                "events": EventSpace(width, height),
                "state": gym.spaces.Box(low, high, dtype=np.float32),
            }
        )
        self._step = 0
        self._image: np.ndarray | None = None
        self._episode_started = False
        self._closed = False
        self.released = False

    @property
    def time_us(self) -> int:
        """Time of the current step: microseconds since the reset (the camera's clock)."""
        return step_time_us(self._step)

    # --- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._check_open()
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"options must be None or a dict; got {options!r}")
        unknown = sorted(set(options or {}) - {"lerobot_new_rollout"})  # what lerobot-eval passes
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}: the real env takes none")
        super().reset(seed=seed)
        self._episode_started = False
        with self._released_on_error():
            self.arm.connect()
            self.camera.restart_clock()
            self._step = 0
            reading = self.camera.read_until(0)
            frame = reading.frames[-1] if reading.frames else self.camera.latest_frame
            if frame is None:
                raise CameraStreamError("the camera delivered no APS frame at the reset")
            self._image = frame.rgb()
            state = self.arm.read_state()
        self._episode_started = True
        return self._observation(empty_events(), state), self._info(0, None)

    def step(self, action):
        self._check_open()
        if not self._episode_started:
            raise RuntimeError("call reset() before step(): RealSo100Env has no episode to step")
        action = self._check_action(action)
        with self._released_on_error():
            sent = self.arm.send(action)
            self._step += 1
            reading = self.camera.read_until(self.time_us)
            if reading.frames:
                self._image = reading.frames[-1].rgb()
            state = self.arm.read_state()
        events = reading.events
        validate_events(events, self.sensor_config.width, self.sensor_config.height)
        truncated = self.max_episode_steps is not None and self._step >= self.max_episode_steps
        obs = self._observation(events, state)
        return obs, 0.0, False, truncated, self._info(events.size, sent)

    def render(self):
        """The newest APS frame (H, W, 3) uint8 (the real camera has no pre-sensor render)."""
        if self.render_mode == "rgb_array" and self._image is not None:
            return self._image.copy()
        return None

    def close(self):
        """Release the arm (torque off, port closed) and the camera; idempotent."""
        if not self._closed:
            self._closed = True
            self._release()
            self.camera.close()
        super().close()

    # --- internals -------------------------------------------------------------------------
    def _release(self) -> None:
        self.arm.release()
        self.released = True
        self._episode_started = False

    @contextmanager
    def _released_on_error(self) -> Iterator[None]:
        try:
            yield
        except BaseException:  # Ctrl-C, a dropped camera stream, a bus error: let go of the arm
            self._release()
            raise

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the env is closed: RealSo100Env.close() was called; make a new env")

    def _check_action(self, action) -> np.ndarray:
        """6 finite real numbers (no bools), clipped to the sim's joint limits like the sim."""
        try:
            a = np.asarray(action)
        except (ValueError, TypeError) as e:
            raise ValueError(f"action must be 6 real numbers; got {action!r}") from e
        if a.dtype.kind not in "iuf":
            raise ValueError(f"action must be real numbers (ints or floats); got dtype {a.dtype}: {action!r}")
        if a.shape != (6,):
            raise ValueError(f"action must have shape (6,) (joint targets in LeRobot SO100 units); got {a.shape}")
        a = a.astype(np.float64)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite; got {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def _observation(self, events: np.ndarray, state: np.ndarray) -> dict:
        low, high = self.observation_space["state"].low, self.observation_space["state"].high
        return {
            "image": self._image.copy(),
            "events": np.ascontiguousarray(events).view(EventArray),
            "state": np.clip(state, low, high),
        }

    def _info(self, n_events: int, sent: np.ndarray | None) -> dict[str, Any]:
        return {
            "is_success": False,
            "score": 0.0,
            "stages": {},
            "t_us": self.time_us,
            "n_events": int(n_events),
            "sent_action": sent,
            "wall_time_s": time.time(),
        }
