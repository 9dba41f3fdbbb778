"""Build the scripted expert of a task from its spec: one way for every task.

The jobs come from the spec's stages (:func:`~evla_sim.experts.jobs.jobs_from_spec`); the open
finger keeps clear of every cup and every object of the spec; the table height (m) is the
spec's. The experts do the same jobs (``EXPERT_KINDS``): ``"timed"``, the minimum-jerk plan of
:class:`~evla_sim.experts.expert.PickAndPlaceExpert` (the default, which every committed
dataset was recorded with); ``"markovian"``, :class:`~evla_sim.experts.markovian.MarkovianExpert`,
whose action is a function of the state alone (an oracle for DAgger); and
``"markovian_settled"``, the same expert closing and opening the jaw only once the arm is at
rest (:data:`SETTLED`), as the timed expert's plan pauses there.
"""

from __future__ import annotations

import mujoco

from evla_sim.envs.task_spec import TaskSpec
from evla_sim.experts.expert import PickAndPlaceExpert
from evla_sim.experts.jobs import jobs_from_spec
from evla_sim.experts.markovian import MarkovianExpert, TrackingParams
from evla_sim.experts.params import ExpertParams

EXPERT_KINDS = ("timed", "markovian", "markovian_settled")
"""The scripted experts (module docstring)."""
SETTLED = TrackingParams(settle_rad_s=0.02)
"""``"markovian_settled"``: every arm joint slower than 0.02 rad/s (about 5 mm/s at the tcp,
0.25 m from the shoulder) before the jaw closes or opens."""


def check_expert_kind(kind) -> str:
    """``kind`` if it names a scripted expert (``EXPERT_KINDS``); else ValueError naming it."""
    if kind not in EXPERT_KINDS:
        raise ValueError(f"expert must be one of {list(EXPERT_KINDS)}; got {kind!r}")
    return kind


def expert_from_spec(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    spec: TaskSpec,
    params: ExpertParams | None = None,
    kind: str = "timed",
) -> PickAndPlaceExpert | MarkovianExpert:
    """The scripted expert ``kind`` (``EXPERT_KINDS``) of the task ``spec`` on the scene
    ``model``/``data`` (built from that spec; `data` is read, never written).

    Raises:
        ValueError: naming the task when no stage yields a job, or naming a bad ``kind``.
        KeyError: when the scene lacks a body the spec names.
    """
    check_expert_kind(kind)
    extra = {} if kind != "markovian_settled" else {"tracking": SETTLED}
    expert = PickAndPlaceExpert if kind == "timed" else MarkovianExpert
    return expert(
        model,
        data,
        jobs_from_spec(spec),
        params or ExpertParams(),
        table_height_m=spec.table_height_m,
        cups=tuple(c.name for c in spec.cups),
        cubes=tuple(o.name for o in spec.objects),
        **extra,
    )


def _env_name(env) -> str:
    base = env.unwrapped
    env_id = getattr(getattr(env, "spec", None), "id", None)
    return type(base).__name__ + (f" ({env_id})" if env_id else "")


def for_env(env, params: ExpertParams | None = None, kind: str = "timed") -> PickAndPlaceExpert | MarkovianExpert:
    """The scripted expert ``kind`` (``EXPERT_KINDS``: ``"timed"`` or ``"markovian"``) of
    ``env``'s task (any wrapper around an env carrying a task spec, ``env.unwrapped.task_spec``:
    every EVLA/* env).

    Returns an object with ``reset()`` (call after each ``env.reset``) and
    ``__call__(obs) -> action`` (float32 (6,), LeRobot SO100 units).

    Raises:
        ValueError: naming the env when it carries no `TaskSpec` or no stage yields a job, or
            naming a bad ``kind``.
    """
    check_expert_kind(kind)
    base = env.unwrapped
    spec = getattr(base, "task_spec", None)
    if not isinstance(spec, TaskSpec):
        raise ValueError(
            f"no scripted expert for {_env_name(env)}: it carries no task spec "
            f"(env.unwrapped.task_spec is {type(spec).__name__}, not an evla_sim.envs.task_spec.TaskSpec)"
        )
    try:
        return expert_from_spec(base.model, base.data, spec, params, kind)
    except ValueError as err:
        raise ValueError(f"no scripted expert for {_env_name(env)}: {err}") from err
