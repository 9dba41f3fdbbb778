"""Scripted privileged-state experts that solve the tasks (they make the demonstrations).

    expert = evla_sim.experts.for_env(env)
    obs, info = env.reset(seed=0)
    expert.reset()
    action = expert(obs)

Experts read the simulator's state (not the camera), so they work at any lux; their motion still
drives the simulated event camera. All of them are one machine,
:class:`~evla_sim.experts.scripted.PickAndPlaceExpert`, configured per task with a list of
:class:`~evla_sim.experts.scripted.PlaceJob` (cube into cup, or cube onto cube).
"""

from __future__ import annotations

from evla_sim.experts.pick_place import PickPlaceExpert
from evla_sim.experts.scripted import ExpertParams, PickAndPlaceExpert, PlaceJob
from evla_sim.experts.sorting import SortingExpert
from evla_sim.experts.stacking import StackingExpert


def for_env(env, params: ExpertParams | None = None):
    """The scripted expert of ``env``'s task (any wrapper around an EVLA/* env).

    Returns an object with ``reset()`` (call after each ``env.reset``) and
    ``__call__(obs) -> action`` (float32 (6,), LeRobot SO100 units).
    """
    from evla_sim.envs.pick_place import PickPlaceEnv
    from evla_sim.envs.sorting import SortingEnv
    from evla_sim.envs.stacking import StackingEnv

    base = env.unwrapped
    params = params or ExpertParams()
    if isinstance(base, PickPlaceEnv):
        spec = base.task_spec
        return PickPlaceExpert(
            base.model, base.data, cube=spec.objects[0].name, cup=spec.cups[0].name,
            params=params, table_height_m=spec.table_height_m,
        )
    if isinstance(base, SortingEnv):
        return SortingExpert(base.model, base.data, base.task_spec, params)
    if isinstance(base, StackingEnv):
        return StackingExpert(base.model, base.data, base.task_spec, params)
    raise ValueError(
        f"no scripted expert for {type(base).__name__}; known: PickPlaceEnv, SortingEnv, StackingEnv"
    )


__all__ = [
    "ExpertParams", "PickAndPlaceExpert", "PickPlaceExpert", "PlaceJob", "SortingExpert", "StackingExpert",
    "for_env",
]
