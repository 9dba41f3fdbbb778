"""Scripted privileged-state experts that solve the tasks (they make the demonstrations).

    expert = evla_sim.experts.for_env(env)
    obs, info = env.reset(seed=0)
    expert.reset()
    action = expert(obs)

Experts read the simulator's state (not the camera), so they work at any lux; their motion still
drives the simulated event camera.
"""

from __future__ import annotations

from evla_sim.experts.pick_place import ExpertParams, PickPlaceExpert


def for_env(env, params: ExpertParams | None = None):
    """The scripted expert of ``env``'s task (any wrapper around an EVLA/* env).

    Returns an object with ``reset()`` (call after each ``env.reset``) and
    ``__call__(obs) -> action`` (float32 (6,), LeRobot SO100 units).
    """
    from evla_sim.envs.pick_place import PickPlaceEnv

    base = env.unwrapped
    if isinstance(base, PickPlaceEnv):
        spec = base.spec_data
        return PickPlaceExpert(
            base.model, base.data, cube=spec.cube_name, cup=spec.cup_name,
            params=params or ExpertParams(), table_height_m=spec.table_height_m,
        )
    raise ValueError(f"no scripted expert for {type(base).__name__}; known: PickPlaceEnv")


__all__ = ["ExpertParams", "PickPlaceExpert", "for_env"]
