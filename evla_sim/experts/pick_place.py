"""The Pick-Place expert: the scripted pick-and-place machine with one job (cube into cup)."""

from __future__ import annotations

import mujoco

from evla_sim.experts.scripted import ExpertParams, PickAndPlaceExpert, PlaceJob


class PickPlaceExpert(PickAndPlaceExpert):
    """Scripted Pick-Place: pick `cube`, drop it into `cup` (see
    :class:`~evla_sim.experts.scripted.PickAndPlaceExpert`).

    Args:
        model, data: the scene; `data` is read, never written.
        cube, cup: body names.
        params: `ExpertParams`.
        table_height_m: table top height (m); default: top of the `table_top` geom.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        cube: str = "cube",
        cup: str = "cup",
        params: ExpertParams = ExpertParams(),
        table_height_m: float | None = None,
    ):
        super().__init__(model, data, [PlaceJob(cube, cup, "cup")], params, table_height_m)
