"""The Sorting expert: the scripted pick-and-place machine with one job per cube (each cube
into the cup its ``*_placed`` stage names), in the order of the task spec's stages."""

from __future__ import annotations

import mujoco

from evla_sim.envs.task_spec import TaskSpec
from evla_sim.experts.scripted import ExpertParams, PickAndPlaceExpert, PlaceJob


def sorting_jobs(spec: TaskSpec) -> list[PlaceJob]:
    """One `PlaceJob` per stage that names a cup: its object into that cup."""
    jobs = [PlaceJob(s.params["object"], s.params["cup"], "cup") for s in spec.stages if "cup" in s.params]
    if not jobs:
        raise ValueError(f"task {spec.task!r} has no stage naming a cup; stages: {[s.name for s in spec.stages]}")
    return jobs


class SortingExpert(PickAndPlaceExpert):
    """Scripted Sorting: each cube into its own cup (see `PickAndPlaceExpert`).

    Args:
        model, data: the Sorting scene; `data` is read, never written.
        spec: the Sorting `TaskSpec` (which cube goes into which cup).
        params: `ExpertParams`.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, spec: TaskSpec,
                 params: ExpertParams = ExpertParams()):
        super().__init__(model, data, sorting_jobs(spec), params, spec.table_height_m,
                         cups=tuple(c.name for c in spec.cups), cubes=tuple(o.name for o in spec.objects))
