"""The plan types of the paper study's recording and training stages: :class:`DatasetPlan` (an
``evla-record`` run) and :class:`PolicyPlan` (an ``evla-train`` run); the study's own plans of them
are :mod:`evla_sim.bench.paper.study`, its sweeps' type :mod:`evla_sim.bench.paper.evaluation_plan`.

Units: illuminance in lux, times in control steps (30 Hz) unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from evla_sim.bench.paper.evaluation_plan import PICK_PLACE
from evla_sim.values import is_integer


@dataclass(frozen=True)
class DatasetPlan:
    """``evla-record`` demonstrations into ``data/<name>`` (regenerated, never committed).

    ``episodes_per_lux`` demonstrations per lux level (half from home, half from random arm
    poses) plus ``recovery`` recovery episodes from random poses, at ``recovery_lux``;
    ``action_noise_deg`` > 0 records them with DART noise injection (``evla-record
    --action-noise-deg``: the executed arm targets noisy, the stored actions the expert's), with
    the correlation time ``action_noise_correlation_s`` (s; ``--action-noise-correlation-s``).
    ``expert`` names the scripted expert (``evla-record --expert``: ``"timed"``, ``"markovian"``
    or ``"markovian_settled"``). ``dagger_policy`` names a study policy that drives the arm while
    the expert (a Markovian one: an oracle) labels every visited state (DAgger, ``evla-record
    --dagger-policy``); it trains first, and a change to it records this dataset again.
    ``max_episode_steps`` cuts each episode (control steps at 30 Hz; None: the task's limit).
    """

    name: str
    lux: tuple[float, ...]
    episodes_per_lux: int
    recovery: int = 0
    recovery_lux: float = 200.0
    task: str = PICK_PLACE
    seed: int = 0
    action_noise_deg: float = 0.0
    action_noise_correlation_s: float = 0.0
    expert: str = "timed"
    dagger_policy: str | None = None
    max_episode_steps: int | None = None

    def __post_init__(self):
        steps = self.max_episode_steps
        if steps is not None and not (is_integer(steps) and steps >= 1):
            raise ValueError(
                f"dataset {self.name}: max_episode_steps must be a whole number >= 1 or None; got {steps!r}"
            )
        if self.dagger_policy is not None and self.expert == "timed":
            raise ValueError(
                f"dataset {self.name}: dagger_policy={self.dagger_policy!r} needs a Markovian expert (an oracle "
                "that labels any state), expert='markovian' or 'markovian_settled'; got expert='timed'"
            )

    def to_dict(self) -> dict:
        """The plan's fields (the noise's, the expert's, the DAgger policy's and the episode cut
        only when set, so the plans without them keep their hashes)."""
        out = asdict(self)
        for name in ("action_noise_deg", "action_noise_correlation_s", "dagger_policy", "max_episode_steps"):
            if not out[name]:
                del out[name]
        if out["expert"] == "timed":
            del out["expert"]
        return out


@dataclass(frozen=True)
class PolicyPlan:
    """An ``evla-train`` run on ``datasets`` (names of :class:`DatasetPlan`), exported to
    ``policies/checkpoints/<name>`` with the recipe ``policies/<name>.json`` (a stage that only
    warm-starts others, :meth:`Study.intermediate`, under ``runs/stages/`` instead).

    ``config`` holds :class:`~evla_sim.policies.evla.EvlaConfig` fields beyond ``fusion``;
    ``execution`` the recipe options that change how the trained checkpoint acts, not what it
    learns (``n_action_steps``, ``temporal_ensemble_coeff``: see
    :func:`~evla_sim.policies.evla.rollout_policy.make_evla_policy`); changing them rewrites the
    recipe and re-runs the evaluations, never the training. ``init_from`` names the study
    policy whose exported weights start this one (``evla-train --init-from``: the paper's
    progressive schedule, :mod:`evla_sim.train.warm_start`); it trains first, and a change to it
    retrains this one."""

    name: str
    datasets: tuple[str, ...]
    fusion: str
    summary: str
    config: dict = field(default_factory=dict)
    execution: dict = field(default_factory=dict)
    steps: int = 4000
    batch_size: int = 32
    seed: int = 0
    init_from: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def training_dict(self) -> dict:
        """The fields that decide what training makes (all but ``execution``; ``init_from``
        only when set, so the plans without it keep their hashes)."""
        out = self.to_dict()
        del out["execution"]
        if out["init_from"] is None:
            del out["init_from"]
        return out
