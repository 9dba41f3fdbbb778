"""Declarative task specs: `tasks/<name>.json` read into a validated, frozen dataclass."""

from __future__ import annotations

import json
from dataclasses import dataclass

from evla_sim.sim.paths import task_path


@dataclass(frozen=True)
class FixedConfiguration:
    """One of a task's fixed evaluation configurations (the same for every policy and lux)."""

    id: int
    cube_xy_m: tuple[float, float]
    cube_yaw_rad: float
    color: str


@dataclass(frozen=True)
class PickPlaceSpec:
    """The Pick-Place task (`tasks/pick_place.json`); lengths in m, angles in rad, times in s."""

    instruction: str
    time_limit_s: float
    table_height_m: float
    colors: tuple[str, ...]
    cube_name: str
    cube_size_m: float
    cube_mass_kg: float
    cup_name: str
    cup_xy_m: tuple[float, float]
    cup_inner_radius_m: float
    cup_height_m: float
    spawn_x_m: tuple[float, float]
    spawn_y_m: tuple[float, float]
    spawn_yaw_rad: tuple[float, float]
    stage_scores: dict
    min_lift_m: float
    fixed_configurations: tuple[FixedConfiguration, ...]

    @classmethod
    def load(cls, name: str = "pick_place.json") -> "PickPlaceSpec":
        path = task_path(name)
        try:
            raw = json.loads(path.read_text())
            spec = cls(
                instruction=raw["instruction"],
                time_limit_s=float(raw["time_limit_s"]),
                table_height_m=float(raw["table_height_m"]),
                colors=tuple(raw["colors"]),
                cube_name=raw["cube"]["name"],
                cube_size_m=float(raw["cube"]["size_m"]),
                cube_mass_kg=float(raw["cube"]["mass_kg"]),
                cup_name=raw["cup"]["name"],
                cup_xy_m=tuple(raw["cup"]["xy_m"]),
                cup_inner_radius_m=float(raw["cup"]["inner_radius_m"]),
                cup_height_m=float(raw["cup"]["height_m"]),
                spawn_x_m=tuple(raw["spawn_region"]["x_m"]),
                spawn_y_m=tuple(raw["spawn_region"]["y_m"]),
                spawn_yaw_rad=tuple(raw["spawn_region"]["yaw_rad"]),
                stage_scores={k: float(v["score"]) for k, v in raw["stages"].items()},
                min_lift_m=float(raw["stages"]["picked"]["min_lift_m"]),
                fixed_configurations=tuple(
                    FixedConfiguration(int(c["id"]), tuple(c["cube_xy_m"]), float(c["cube_yaw_rad"]), c["color"])
                    for c in raw["fixed_configurations"]
                ),
            )
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as err:
            raise ValueError(f"malformed task spec {path}: {err!r}") from err
        spec.validate(str(path))
        return spec

    def validate(self, where: str = "task spec") -> None:
        for name in ("spawn_x_m", "spawn_y_m", "spawn_yaw_rad"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{where}: {name} range {lo}..{hi} is empty")
        if abs(sum(self.stage_scores.values()) - 1.0) > 1e-9:
            raise ValueError(f"{where}: stage scores {self.stage_scores} do not sum to 1")
        ids = [c.id for c in self.fixed_configurations]
        if ids != list(range(len(ids))):
            raise ValueError(f"{where}: fixed configuration ids must be 0..n-1 in order; got {ids}")
        for c in self.fixed_configurations:
            if c.color not in self.colors:
                raise ValueError(f"{where}: configuration {c.id} has colour {c.color!r}, not in {self.colors}")
