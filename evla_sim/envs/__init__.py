"""The EVLA/* Gymnasium envs. Every registration lives here, with string entry points, so
importing this module imports neither MuJoCo nor any env code.

    import gymnasium as gym
    import evla_sim  # registers the ids
    env = gym.make("EVLA/PickPlace-v0", lux=20)
"""

import json

from gymnasium.envs.registration import register, registry

from evla_sim.paths import task_path
from evla_sim.robot import CONTROL_HZ

ENVS = {
    "EVLA/PickPlace-v0": ("evla_sim.envs.pick_place:PickPlaceEnv", "pick_place.json"),
    "EVLA/Sorting-v0": ("evla_sim.envs.sorting:SortingEnv", "sorting.json"),
    "EVLA/Stacking-v0": ("evla_sim.envs.stacking:StackingEnv", "stacking.json"),
}
"""Each id's entry point and task file (``tasks/<file>``)."""

TASK_IDS: tuple[str, ...] = tuple(ENVS)
"""The paper's three tasks, the ids every command defaults to."""

STUDY_EPISODE_STEPS: dict[str, int] = {"EVLA/PickPlace-v0": 600, "EVLA/Sorting-v0": 1200, "EVLA/Stacking-v0": 600}
"""The study's episode cut per task (control steps at 30 Hz), about 2.4 times the scripted
expert's mean episode on the fixed configurations (Pick-Place: 600 = 20 s against ~250 steps;
Sorting, two cubes: 1200 = 40 s against ~520; Stacking: 600 against ~245), shorter than the
registered time limits (60, 90 and 60 s) so that a stuck policy costs less:
``evla-bench pipeline``'s evaluations and ``lerobot-eval --env.type=evla``'s default."""


def time_limit_s(task_file: str) -> float:
    """The episode time limit (s) of a task file: its ``time_limit_s``, read with the json module
    alone (the full spec, :func:`~evla_sim.envs.task_spec.load_task_spec`, is env code)."""
    path = task_path(task_file)
    value = json.loads(path.read_text()).get("time_limit_s")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{path}: time_limit_s must be a number > 0; got {value!r}")
    return float(value)


for env_id, (entry_point, task_file) in ENVS.items():
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, max_episode_steps=round(time_limit_s(task_file) * CONTROL_HZ))


def registered_ids() -> list[str]:
    """Every registered EVLA/* id, sorted (ours and any a user registered under EVLA/)."""
    return sorted(i for i in registry if i.startswith("EVLA/"))
