"""An EVLA/* env with LeRobot's observation convention, for ``lerobot-eval`` (the
``lerobot_env_evla`` plugin registers it as ``lerobot_env_evla/<Task>-v0``).

LeRobot 0.6.1's evaluation loop (``lerobot/scripts/lerobot_eval.py``,
``lerobot/envs/utils.py:preprocess_observation``) reads ``{"pixels": {camera: HxWx3 uint8},
"agent_pos": float32[...]}`` and maps ``pixels/<camera>`` to ``observation.images.<camera>`` and
``agent_pos`` to ``observation.state``. :class:`LeRobotObservation` gives:

* ``pixels/wrist``: the APS frame; ``pixels/wrist_events``: the event frame of an
  :class:`~evla_sim.events.EventFrameSpec` (built from the raw events by
  :class:`~evla_sim.events.EventFrameBuilder`, the same frames evla-record stores), so the
  feature names equal an evla-sim dataset's ``observation.images.wrist`` and
  ``observation.images.wrist_events``;
* ``agent_pos``: the joint state (LeRobot SO100 units);
* the raw events are not part of it (they vary in length; vector envs need fixed shapes).

It also supplies what ``lerobot-eval`` expects of an env: the reset option
``lerobot_new_rollout`` is accepted and dropped (the EVLA envs refuse unknown options),
``task_description`` is the instruction, and ``render_mode`` is ``"rgb_array"`` (its video
writer calls ``render()``). Success is the env's ``info["is_success"]``, untouched.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from evla_sim.events.spec import EventFrameBuilder, EventFrameSpec

LEROBOT_RESET_OPTIONS = ("lerobot_new_rollout",)
"""Reset options LeRobot's evaluation loop passes, which the EVLA envs do not know."""


class LeRobotObservation(gym.Wrapper):
    """The wrapper (module docstring).

    Args:
        env: an EVLA/* env (created with ``render_mode="rgb_array"`` for videos).
        event_frame: the event frame's spec; None: no ``wrist_events`` camera.
        config: a fixed evaluation configuration (0..9) used at every reset, or None for the
            env's random spawns from the reset seed.
    """

    def __init__(self, env: gym.Env, event_frame: EventFrameSpec | None = EventFrameSpec(), config: int | None = None):
        super().__init__(env)
        base = env.unwrapped
        cfg = base.sensor_config
        self._builder = (
            None if event_frame is None else EventFrameBuilder(event_frame, cfg.height, cfg.width, cfg.bayer)
        )
        self._config = config
        image = gym.spaces.Box(0, 255, (cfg.height, cfg.width, 3), np.uint8)
        cameras = {"wrist": image}
        if self._builder is not None:
            cameras["wrist_events"] = image
        state = env.observation_space["state"]
        self.observation_space = gym.spaces.Dict(
            {
                "pixels": gym.spaces.Dict(cameras),
                "agent_pos": gym.spaces.Box(state.low, state.high, state.shape, np.float32),
            }
        )

    @property
    def task_description(self) -> str:
        return str(self.env.unwrapped.task)

    def _observation(self, obs: dict, info: dict) -> dict[str, Any]:
        pixels = {"wrist": np.asarray(obs["image"])}
        if self._builder is not None:
            self._builder.append(obs["events"])
            pixels["wrist_events"] = self._builder.frame(int(info["t_us"]))
        return {"pixels": pixels, "agent_pos": np.asarray(obs["state"], dtype=np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = {k: v for k, v in dict(options or {}).items() if k not in LEROBOT_RESET_OPTIONS}
        if self._config is not None:
            options.setdefault("config", self._config)
        obs, info = self.env.reset(seed=seed, options=options)
        if self._builder is not None:
            self._builder.reset()
        return self._observation(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(action, dtype=np.float32))
        return self._observation(obs, info), reward, terminated, truncated, info


def make_lerobot_env(
    task_id: str,
    event_frame: dict | None = None,
    events: bool = True,
    config: int | None = None,
    render_mode: str = "rgb_array",
    **env_kwargs,
) -> LeRobotObservation:
    """``task_id`` (an EVLA/* id) with ``env_kwargs`` (lux, exposure_s, ...), wrapped
    (:class:`LeRobotObservation`). ``event_frame``: the spec as a dict (None: the default
    spec); ``events=False``: no event camera. The time limit is the caller's (the registered
    plugin id's ``max_episode_steps``)."""
    import evla_sim  # noqa: F401  (registers EVLA/*)

    env = gym.make(task_id, render_mode=render_mode, disable_env_checker=True, **env_kwargs).unwrapped
    spec = None if not events else EventFrameSpec.from_dict(event_frame) if event_frame else EventFrameSpec()
    return LeRobotObservation(env, spec, config)
