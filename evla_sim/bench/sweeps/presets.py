"""Named sweeps: what a preset is, and the presets that are no paper table.

A preset fixes the columns (conditions: lux and exposure) and the rows (policy variants: changes
to the event frame the policy reads, such as the window or the representation, see
:class:`~evla_sim.events.EventFrameSpec`, or to the camera's constants, applied to every policy
recipe given).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from evla_sim.envs.kwargs import sensor_config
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
    :class:`~evla_sim.events.EventFrameSpec` that this row changes, and ``sensor`` the camera
    fields it changes, as the env's ``sensor_overrides`` (``{"aps": {...}, "dvs": {...}}`` of
    :class:`~evla_sim.sensors.ApsConfig` / :class:`~evla_sim.sensors.DvsConfig` fields; merged
    over the sweep's own, field by field). Both are validated when the preset is defined. A
    policy that reads no event frame (the scripted expert) is unaffected by ``event_frame``; one
    that reads no camera, by ``sensor``."""

    label: str = ""
    event_frame: dict = field(default_factory=dict)
    sensor: dict = field(default_factory=dict)

    def __post_init__(self):
        EventFrameSpec().replace(**self.event_frame)  # raises ValueError naming a bad field or value
        if self.sensor:
            sensor_config(346, 260, 0.010, False, True, True, 0, self.sensor)  # the same: a bad field or value

    def to_dict(self) -> dict:
        """The row as JSON values, without ``sensor`` when it changes no camera field (so a
        preset hashes, and a job records, as before variants had one)."""
        out = dataclasses.asdict(self)
        if not self.sensor:
            del out["sensor"]
        return out

    def sensor_overrides(self, base: dict | None) -> dict | None:
        """``base`` (the sweep's ``sensor_overrides``, or None) with this row's ``sensor``
        fields over it; ``base`` itself when the row changes no camera field."""
        if not self.sensor:
            return base
        merged = {part: dict(fields) for part, fields in (base or {}).items()}
        for part, fields in self.sensor.items():
            merged[part] = {**merged.get(part, {}), **fields}
        return merged


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    conditions: tuple[Condition, ...]
    variants: tuple[Variant, ...] = (Variant(),)
    tasks: tuple[str, ...] = ("EVLA/PickPlace-v0",)

    def to_dict(self) -> dict:
        """The preset as JSON values, each variant as :meth:`Variant.to_dict` gives it."""
        return {**dataclasses.asdict(self), "variants": [v.to_dict() for v in self.variants]}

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


def lux_conditions(*levels: float) -> tuple[Condition, ...]:
    """One column per illuminance (lux), at the default 10 ms exposure."""
    return tuple(Condition(f"{lx:g} lux", float(lx)) for lx in levels)


def blur_conditions(*exposures_ms: float) -> tuple[Condition, ...]:
    """One column per APS exposure (ms), the light lowered to keep :data:`REFERENCE_LUX_S`: the
    frames stay as bright and blur more."""
    return tuple(Condition(f"{ms:g} ms", REFERENCE_LUX_S / (ms / 1000.0), ms / 1000.0) for ms in exposures_ms)


GENERAL_PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("main", "the main job: 200, 75, 40 and 20 lux", lux_conditions(200, 75, 40, 20)),
        Preset("smoke", "a quick check (CI): 200 and 20 lux", lux_conditions(200, 20)),
        Preset(
            "competence",
            "closed-loop competence of the learned policies: their training light and the dark",
            lux_conditions(200, 75, 25, 20),
        ),
    )
}
"""The presets that are no paper table; each paper table's preset is defined with its
evaluation and the paper's numbers in :mod:`evla_sim.bench.paper.evaluations`, whose
``get_preset`` looks up both."""
