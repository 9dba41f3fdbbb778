"""Named sweeps that mirror the paper's tables.

A preset fixes the columns (conditions: lux and exposure) and the rows (policy variants: changes
to the event frame the policy reads, such as the window or the representation, applied to every
policy recipe given; see :class:`~evla_sim.events.EventFrameSpec`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from evla_sim.events.spec import EventFrameSpec

REFERENCE_LUX_S = 200.0 * 0.010
"""Brightness of the paper's well-lit condition (200 lux x 10 ms); the blur preset keeps it."""


@dataclass(frozen=True)
class Condition:
    """One table column: scene illuminance (lux) and APS exposure (s)."""

    label: str
    lux: float
    exposure_s: float = 0.010


@dataclass(frozen=True)
class Variant:
    """One table row per policy recipe: ``event_frame`` holds the fields of the recipe's
    :class:`~evla_sim.events.EventFrameSpec` that this row changes (validated when the preset is
    defined). A policy that reads no event frame (the scripted expert) is unaffected."""

    label: str = ""
    event_frame: dict = field(default_factory=dict)

    def __post_init__(self):
        EventFrameSpec().replace(**self.event_frame)  # raises ValueError naming a bad field or value


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    conditions: tuple[Condition, ...]
    variants: tuple[Variant, ...] = (Variant(),)
    tasks: tuple[str, ...] = ("EVLA/PickPlace-v0",)

    def with_lux(self, lux: list[float] | tuple[float, ...]) -> Preset:
        """This preset restricted to its conditions at the given illuminances (lux), in the
        preset's order. Raises ValueError naming a level the preset does not have."""
        have = [c.lux for c in self.conditions]
        missing = [lx for lx in lux if lx not in have]
        if missing:
            raise ValueError(
                f"preset {self.name!r} has no condition at {', '.join(f'{lx:g}' for lx in missing)} lux; "
                f"its levels: {', '.join(f'{lx:g}' for lx in have)}"
            )
        return dataclasses.replace(self, conditions=tuple(c for c in self.conditions if c.lux in lux))


def _lux(*levels: float) -> tuple[Condition, ...]:
    return tuple(Condition(f"{lx:g} lux", float(lx)) for lx in levels)


def _blur(*exposures_ms: float) -> tuple[Condition, ...]:
    return tuple(Condition(f"{ms:g} ms", REFERENCE_LUX_S / (ms / 1000.0), ms / 1000.0) for ms in exposures_ms)


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("main", "the main job: 200, 75, 40 and 20 lux", _lux(200, 75, 40, 20)),
        Preset("smoke", "a quick check (CI): 200 and 20 lux", _lux(200, 20)),
        Preset("lowlight", "paper Tab. 1: 75 .. 20 lux", _lux(75, 40, 35, 30, 25, 20)),
        Preset("extreme", "paper Tab. S1: 15 .. 2 lux", _lux(15, 10, 8, 6, 4, 2)),
        Preset(
            "blur",
            "paper Tab. 3: exposure 100-1000 ms, lux lowered to keep 200 lux x 10 ms of light",
            _blur(100, 200, 300, 400, 500, 1000),
            tasks=("EVLA/PickPlace-v0", "EVLA/Sorting-v0"),
        ),
        Preset(
            "ood",
            "paper Tab. 2: the training illuminance (200 lux) and unseen ones",
            (Condition("200 lux (train)", 200.0),) + _lux(100, 75, 40, 30, 20),
        ),
        Preset(
            "windows",
            "paper Tab. 4: fixed-duration vs recent-count event windows",
            _lux(75, 40, 35, 30, 25, 20),
            variants=tuple(
                [
                    Variant(f"{ms} ms window", {"window": "fixed_duration", "window_size": ms * 1000})
                    for ms in (5, 20, 40)
                ]
                + [Variant(f"{n} events", {"window": "recent_count", "window_size": n}) for n in (500, 2000, 4000)]
            ),
        ),
        Preset(
            "representations",
            "paper Tab. S4: event representations",
            _lux(75, 40, 30, 20),
            variants=tuple(
                Variant(name.replace("_", " "), {"representation": name})
                for name in ("voxel_grid", "time_surface", "polarity_sum", "count")
            ),
        ),
        Preset(
            "sorting", "paper Tab. S5: Sorting, 75 .. 20 lux", _lux(75, 40, 35, 30, 25, 20), tasks=("EVLA/Sorting-v0",)
        ),
        Preset(
            "stacking",
            "paper Tab. S5: Stacking, 75 .. 20 lux",
            _lux(75, 40, 35, 30, 25, 20),
            tasks=("EVLA/Stacking-v0",),
        ),
        Preset(
            "competence",
            "closed-loop competence of the learned policies: their training light and the dark",
            _lux(200, 75, 25, 20),
        ),
    )
}


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    return PRESETS[name]
