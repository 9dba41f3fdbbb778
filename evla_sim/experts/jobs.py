"""What the scripted expert does: :class:`PlaceJob` s, read from a task spec's stages.

A stage whose params name an ``object`` and a ``cup`` gives a cube-into-cup job, one naming an
``object`` and an ``on`` cube a stacking job, in the order of the spec's stages. Each job's
grasp check after the lift uses the ``min_lift_m`` (m) of the stage that names the same cube as
its ``object`` (the task's "picked" stage), so the expert retries exactly when the task would
not credit the pick.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from evla_sim.envs.task_spec import TaskSpec
from evla_sim.experts import grasp
from evla_sim.experts.motion import yaw_of
from evla_sim.experts.params import ExpertParams
from evla_sim.sim import stages

DEFAULT_MIN_LIFT_M = 0.02
"""Lift (m) the grasp check requires of a job built without a spec (the tasks' value)."""


@dataclass(frozen=True)
class PlaceJob:
    """One pick-and-place: pick the cube body ``cube``, then put it into the cup body ``target``
    (``kind="cup"``) or stack it on the cube body ``target`` (``kind="stack"``). After the lift
    the cube must be at least ``min_lift_m`` (m) above its resting height and between the
    fingers, or the expert tries the grasp again."""

    cube: str
    target: str
    kind: str = "cup"
    min_lift_m: float = DEFAULT_MIN_LIFT_M

    def __post_init__(self):
        if self.kind not in ("cup", "stack"):
            raise ValueError(f"PlaceJob kind must be 'cup' or 'stack'; got {self.kind!r}")
        if self.cube == self.target:
            raise ValueError(f"PlaceJob cube and target must differ; got {self.cube!r} twice")
        if not self.min_lift_m > 0:
            raise ValueError(f"PlaceJob min_lift_m={self.min_lift_m!r} must be positive (m)")


def min_lift_m(spec: TaskSpec, cube: str, default: float = DEFAULT_MIN_LIFT_M) -> float:
    """The ``min_lift_m`` (m) of the spec's stages that name ``cube`` as their ``object``;
    ``default`` if none does. ValueError naming the stages if they disagree."""
    values = {
        s.name: float(s.params["min_lift_m"])
        for s in spec.stages
        if s.params.get("object") == cube and "min_lift_m" in s.params
    }
    if len(set(values.values())) > 1:
        raise ValueError(f"task {spec.task!r}: stages disagree on min_lift_m of {cube!r}: {values}")
    return next(iter(values.values()), default)


def jobs_from_spec(spec: TaskSpec) -> list[PlaceJob]:
    """The spec's jobs, in the order of its stages (see the module docstring).

    Raises:
        ValueError: naming the task and its stages when no stage yields a job, or the stage
            that names both a ``cup`` and an ``on`` cube.
    """
    jobs = []
    for s in spec.stages:
        p = s.params
        if "object" not in p:
            continue
        if "cup" in p and "on" in p:
            raise ValueError(f"task {spec.task!r}: stage {s.name!r} names both cup={p['cup']!r} and on={p['on']!r}")
        if "cup" in p:
            jobs.append(PlaceJob(p["object"], p["cup"], "cup", min_lift_m(spec, p["object"])))
        elif "on" in p:
            jobs.append(PlaceJob(p["object"], p["on"], "stack", min_lift_m(spec, p["object"])))
    if not jobs:
        raise ValueError(
            f"task {spec.task!r} has no stage naming an 'object' and a 'cup' or an 'on' cube; "
            f"stages: {[(s.name, dict(s.params)) for s in spec.stages]}"
        )
    return jobs


@dataclass(frozen=True)
class JobScene:
    """What an expert reads of the scene for its jobs: the ``jobs`` (a tuple), the ``cups`` the
    open finger keeps clear of (default: every cup target of the jobs), the half edge (m) of
    each cube it keeps clear of or carries (``halves``; default cubes: those the jobs name) and
    the table top height (m; default: the top of the ``table_top`` geom)."""

    jobs: tuple[PlaceJob, ...]
    cups: tuple[str, ...]
    halves: dict[str, float]
    table_height_m: float

    @classmethod
    def of(
        cls,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        jobs,
        expert: str,
        table_height_m: float | None = None,
        cups: tuple[str, ...] | None = None,
        cubes: tuple[str, ...] | None = None,
    ) -> JobScene:
        """The scene of ``jobs`` (see the class docstring). ValueError naming ``expert`` when
        there is no job; KeyError when the scene lacks a body a job names."""
        jobs = tuple(jobs)
        if not jobs:
            raise ValueError(f"{expert} needs at least one PlaceJob; got none")
        for j in jobs:
            model.body(j.cube), model.body(j.target)  # raise KeyError early on bad names
        if cups is None:
            cups = tuple(dict.fromkeys(j.target for j in jobs if j.kind == "cup"))
        if cubes is None:
            cubes = tuple(dict.fromkeys([j.cube for j in jobs] + [j.target for j in jobs if j.kind == "stack"]))
        if table_height_m is None:
            table_height_m = float(data.geom("table_top").xpos[2] + model.geom("table_top").size[2])
        return cls(jobs, tuple(cups), {c: stages.cube_half_size_m(model, c) for c in cubes}, table_height_m)

    def grasp_pose(
        self, model: mujoco.MjModel, data: mujoco.MjData, job: PlaceJob, params: ExpertParams, max_roll_rad: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """tcp position (m), rotation and jaw yaw (rad) of the grasp of ``job``'s cube where it
        is now (:mod:`evla_sim.experts.grasp`), the wrist rolled at most ``max_roll_rad``."""
        cube = data.body(job.cube).xpos.copy()
        discs = grasp.keep_out_discs(model, data, self.cups, self.halves, job.cube, params)
        yaw = grasp.grasp_yaw(cube, yaw_of(data.body(job.cube).xmat), discs, params.open_finger_reach_m, max_roll_rad)
        pos, rot = grasp.grasp_pose(cube, yaw, self.halves[job.cube], self.table_height_m, params)
        return pos, rot, yaw

    def above_target(self, data: mujoco.MjData, job: PlaceJob, z_m: float, tcp: np.ndarray) -> np.ndarray:
        """tcp target above ``job``'s target at height ``z_m`` (m), with the tcp at ``tcp`` (see
        :func:`evla_sim.experts.grasp.above_target`)."""
        offset = data.body(job.cube).xpos[:2] - tcp[:2] if job.kind == "stack" else None
        return grasp.above_target(data.body(job.target).xpos.copy(), z_m, offset)

    def release_height(
        self, model: mujoco.MjModel, data: mujoco.MjData, job: PlaceJob, tcp_z_m: float, params: ExpertParams
    ) -> float:
        """tcp height at ``job``'s release (m), the tcp now at ``tcp_z_m``: the held cube's
        bottom just above the cup rim or the bottom cube's top."""
        below = float(max(0.0, tcp_z_m - data.body(job.cube).xpos[2]))  # the held cube under the tcp
        half = self.halves[job.cube]
        if job.kind == "stack":
            top = data.body(job.target).xpos[2] + self.halves[job.target]
            return grasp.stack_release_height(top, half, below, params)
        rim = grasp.cup_rim_height(model, data, job.target)
        return grasp.cup_release_height(rim, half, below, self.table_height_m, params)
