"""The Stacking expert: the scripted pick-and-place machine with one stacking job (the
``stacked`` stage's ``object`` onto its ``on`` cube)."""

from __future__ import annotations

import mujoco

from evla_sim.envs.task_spec import TaskSpec
from evla_sim.experts.scripted import ExpertParams, PickAndPlaceExpert, PlaceJob


class StackingExpert(PickAndPlaceExpert):
    """Scripted Stacking: pick the top cube, set it on the bottom cube (see
    `PickAndPlaceExpert`; the release leaves `ExpertParams.stack_clearance_m` of drop).

    Args:
        model, data: the Stacking scene; `data` is read, never written.
        spec: the Stacking `TaskSpec` (its ``stacked`` stage names the two cubes).
        params: `ExpertParams`.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, spec: TaskSpec,
                 params: ExpertParams = ExpertParams()):
        stack = spec.stage("stacked").params
        super().__init__(model, data, [PlaceJob(stack["object"], stack["on"], "stack")], params,
                         spec.table_height_m, cups=(), cubes=tuple(o.name for o in spec.objects))
