"""The wrist camera's radiance stream during one scripted-expert episode, labelled by phase.

:func:`record_expert_stream` runs a task's scripted expert through the full env on one fixed
test configuration and keeps every render the env feeds its DAVIS346 (as uint8, with its time
and the feed's keyword arguments), with the expert's phase at each control step. Feeding the
stream again to a fresh camera at another lux, with or without noise, gives the event rates of
a real episode, phase by phase, without rendering again.

Phases. The expert's script (:class:`~evla_sim.experts.expert.PickAndPlaceExpert`) moves at two
speeds: the grasp and the placing (``descend``, ``close``, ``settle``, ``lift``, ``lower``,
``release``, ``drop_settle``) run at its slow Cartesian speed or hold still, while ``approach``,
``carry``, ``retreat`` and ``home`` are its fast joint and Cartesian moves. :data:`SLOW_PHASES`
lists the first group: the paper's "approach and grasp", where the camera sees least motion and
event noise matters most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

SLOW_PHASES = ("descend", "close", "settle", "lift", "lower", "release", "drop_settle")
"""Expert phases at slow speed or holding still (see the module docstring)."""


@dataclass(frozen=True)
class WristStream:
    """Renders of one expert episode as the env fed them to its sensor.

    ``renders``: (N, H, W, 3) uint8; ``t_us``: (N,) int64 render times since the reset;
    ``feed_kwargs``: the keyword arguments the env passed with them (besides lux);
    ``sensor_config``: the env's :class:`~evla_sim.sensors.Davis346Config`;
    ``step_end_us``: (S,) end time of each control step; ``phases``: the expert's phase during
    each step; ``success``: whether the episode succeeded.
    """

    env_id: str
    config: int
    renders: np.ndarray
    t_us: np.ndarray
    feed_kwargs: dict
    sensor_config: object
    step_end_us: np.ndarray
    phases: tuple[str, ...]
    success: bool

    def phase_of(self, t_us: np.ndarray) -> np.ndarray:
        """The phase (string array) of the control step that contains each time (us); events at
        a step's end time belong to that step, as the env returns them with it."""
        step = np.searchsorted(self.step_end_us, t_us, side="left")
        step = np.minimum(step, len(self.phases) - 1)
        return np.asarray(self.phases, dtype=object)[step]

    def duration_s(self, phases: tuple[str, ...] | list[str]) -> float:
        """Total duration (s) of the control steps whose phase is in ``phases``."""
        starts = np.concatenate([[0], self.step_end_us[:-1]])
        keep = np.isin(np.asarray(self.phases, dtype=object), list(phases))
        return float((self.step_end_us - starts)[keep].sum() * 1e-6)


class _RecordingSensor:
    """Stands in for the env's camera: forwards every call and keeps what ``feed`` received."""

    def __init__(self, sensor):
        self._sensor = sensor
        self.renders: list[np.ndarray] = []
        self.times: list[int] = []
        self.kwargs: dict = {}

    def feed(self, radiance, t_us, lux, **kwargs):
        self.renders.append(np.array(radiance, copy=True))
        self.times.append(int(t_us))
        self.kwargs = kwargs
        return self._sensor.feed(radiance, t_us, lux, **kwargs)

    def __getattr__(self, name):
        return getattr(self._sensor, name)


def record_expert_stream(
    env_id: str = "EVLA/PickPlace-v0", config: int = 3, lux: float = 200.0, seed: int = 0, progress: bool = True
) -> WristStream:
    """Run the scripted expert on fixed configuration ``config`` of ``env_id`` and record the
    wrist camera's stream (see the module docstring). Renders once: ~1 render per 6 ms here."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers the envs)
    from evla_sim.experts import for_env

    env = gym.make(env_id, lux=lux)
    base = env.unwrapped
    try:
        env.reset(seed=seed, options={"config": config})
        # the env makes its camera at the first reset; the reset's render is its first frame
        recorder = _RecordingSensor(base.sensor)
        recorder.renders.append(base._last_render.copy())
        recorder.times.append(0)
        base.sensor = recorder
        expert = for_env(env)
        expert.reset()
        phases, ends = [], []
        success = False
        bar = tqdm(total=env.spec.max_episode_steps, desc=f"{env_id} config {config}", disable=not progress)
        while not expert.done:
            action = expert()
            phases.append(expert.phase)
            _obs, _reward, terminated, truncated, info = env.step(action)
            ends.append(base.time_us)
            bar.update()
            success = bool(info["is_success"])
            if terminated or truncated:
                break
        bar.close()
    finally:
        if isinstance(base.sensor, _RecordingSensor):
            base.sensor = base.sensor._sensor
        env.close()
    return WristStream(
        env_id=env_id,
        config=config,
        renders=np.stack(recorder.renders),
        t_us=np.asarray(recorder.times, dtype=np.int64),
        feed_kwargs=dict(recorder.kwargs),
        sensor_config=recorder._sensor.config,
        step_end_us=np.asarray(ends, dtype=np.int64),
        phases=tuple(phases),
        success=success,
    )
