"""Scripted privileged-state experts that solve the tasks (they make the demonstrations).

    expert = evla_sim.experts.for_env(env)
    obs, info = env.reset(seed=0)
    expert.reset()
    action = expert(obs)

Experts read the simulator's state (not the camera), so they work at any lux; their motion still
drives the simulated event camera. Every task uses the same jobs, the
:class:`~evla_sim.experts.jobs.PlaceJob` s (cube into cup, or cube onto cube) that the task
spec's stages name, run by one of two machines: :class:`~evla_sim.experts.expert.PickAndPlaceExpert`
(``kind="timed"``, the default: a plan of timed minimum-jerk moves) or
:class:`~evla_sim.experts.markovian.MarkovianExpert` (``kind="markovian"``: every action a
function of the state, so it is also an oracle for any state, e.g. for DAgger).

Modules:
    params  -- `ExpertParams`: speeds, heights, clearances, times.
    motion  -- minimum-jerk `Segment` s and angle helpers.
    grasp   -- grasp yaw and pose, keep-out discs, cup radius, release heights.
    jobs    -- `PlaceJob`, `jobs_from_spec` (the jobs a task spec's stages name).
    expert  -- `PickAndPlaceExpert`, the state machine of timed minimum-jerk moves.
    markovian -- `MarkovianExpert`, whose action is a function of the state (an oracle).
    build   -- `for_env`, `expert_from_spec`, `EXPERT_KINDS`.
"""

from __future__ import annotations

from evla_sim.experts.build import EXPERT_KINDS, check_expert_kind, expert_from_spec, for_env
from evla_sim.experts.expert import PickAndPlaceExpert
from evla_sim.experts.jobs import DEFAULT_MIN_LIFT_M, PlaceJob, jobs_from_spec
from evla_sim.experts.markovian import MarkovianExpert, TrackingParams
from evla_sim.experts.params import ExpertParams

__all__ = [
    "DEFAULT_MIN_LIFT_M",
    "EXPERT_KINDS",
    "ExpertParams",
    "MarkovianExpert",
    "PickAndPlaceExpert",
    "PlaceJob",
    "TrackingParams",
    "check_expert_kind",
    "expert_from_spec",
    "for_env",
    "jobs_from_spec",
]
