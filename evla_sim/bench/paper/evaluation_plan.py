"""What an evaluation of the paper study is: a :class:`PaperTable` (the paper's numbers for one of
its tables) and an :class:`EvaluationPlan` (the sweep that scores it), with the degradations a
table's columns can step through. The study's evaluations themselves are in
:mod:`evla_sim.bench.paper.evaluations`.

A table's columns are levels of one degradation: scene illuminance (``unit="lux"``, harsher
when darker) or APS exposure time (``unit="ms"``, harsher when longer; the ``blur`` preset keeps
lux x exposure at the well-lit 200 lux x 10 ms, so the frames stay as bright and blur more).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from evla_sim.bench.sweeps.presets import Preset
from evla_sim.envs import STUDY_EPISODE_STEPS

PICK_PLACE = "EVLA/PickPlace-v0"
SORTING = "EVLA/Sorting-v0"
STACKING = "EVLA/Stacking-v0"


UNITS: dict[str, str] = {
    "lux": "scene illuminance (lux); harsher when lower",
    "ms": "APS exposure time (ms); harsher when longer",
}
"""The degradations a table's columns can step through (module docstring)."""


def condition_level(condition: dict, unit: str) -> float:
    """A sweep condition's (``{"lux", "exposure_s", ...}``) level on a table's axis: its lux,
    or its exposure in ms."""
    if unit == "lux":
        return float(condition["lux"])
    if unit == "ms":
        return round(1000.0 * float(condition["exposure_s"]), 6)
    raise ValueError(f"unknown table unit {unit!r}; known: {', '.join(UNITS)}")


def mildest_first(levels, unit: str) -> list[float]:
    """``levels`` from the mildest to the harshest: lux descending, exposure ascending."""
    return sorted(levels, reverse=unit == "lux")


@dataclass(frozen=True)
class PaperTable:
    """One of the paper's tables: ``title``, its column ``levels`` in ``unit`` (a key of
    :data:`UNITS`) and ``rows`` {sim row (a policy, or ``"policy / variant"``): (the paper's
    label, its success % per level, or None: no paper row)}; ``rows_from`` {row: evaluation}
    names rows another evaluation's sweep scored; ``comparisons`` the (policy, baseline) pairs
    the paper's claims rest on; ``pooled``: the paper's table has a mean over its levels (Tab. 4,
    Tab. S4), so each pair is also compared on all the levels' episodes at once."""

    title: str
    levels: tuple[float, ...]
    rows: dict[str, tuple[str, tuple[float | None, ...] | None]]
    rows_from: dict[str, str] = field(default_factory=dict)
    comparisons: tuple[tuple[str, str], ...] = ()
    unit: str = "lux"
    pooled: bool = False

    def __post_init__(self):
        if self.unit not in UNITS:
            raise ValueError(f"PaperTable {self.title!r}: unknown unit {self.unit!r}; known: {', '.join(UNITS)}")
        for row, (_, values) in self.rows.items():
            if values is not None and len(values) != len(self.levels):
                raise ValueError(
                    f"PaperTable {self.title!r}: row {row!r} has {len(values)} values for {len(self.levels)} levels"
                )


@dataclass(frozen=True)
class EvaluationPlan:
    """An ``evla-bench run`` of ``preset`` for ``policies`` (recipe names) into
    ``benchmarks/results/<name>``: the fixed configurations ``configs`` (None: all 10) x
    ``seeds``, each episode cut at ``max_episode_steps`` (the study's cut,
    :data:`evla_sim.envs.STUDY_EPISODE_STEPS`); ``variants`` keeps only the preset's rows of
    those labels, ``lux`` its columns at those levels and ``tasks`` its tasks of those ids (all
    if empty). ``paper``: the paper's table it reproduces (not part of what the sweep runs, so
    not of its inputs' hash)."""

    name: str
    preset: Preset
    policies: tuple[str, ...]
    seeds: tuple[int, ...] = (0, 1)
    variants: tuple[str, ...] = ()
    max_episode_steps: int = STUDY_EPISODE_STEPS[PICK_PLACE]
    lux: tuple[float, ...] = ()
    configs: tuple[int, ...] | None = None
    tasks: tuple[str, ...] = ()
    paper: PaperTable | None = None

    def to_dict(self) -> dict:
        """What the sweep runs (all fields but ``paper``; the preset by its name, whose contents
        the evaluation's inputs hold on their own; ``tasks`` only when it cuts the preset's, so
        the inputs of the evaluations that run all of them hash as before)."""
        out = asdict(self)
        del out["paper"]
        out["preset"] = self.preset.name
        if not self.tasks:
            del out["tasks"]
        return out
