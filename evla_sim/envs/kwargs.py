"""The envs' plain kwargs: checks that name a bad value, and the camera configuration built from
them. Every env kwarg is a JSON value with its unit in its name (``lux``, ``exposure_s``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from evla_sim.sensors import ApsConfig, Davis346Config, DvsConfig


def bool_arg(name: str, value: Any) -> bool:
    """``value`` if it is a real boolean (Python or numpy), else ValueError: a string such as
    "no" or "False" would otherwise count as True."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False; got {value!r} ({type(value).__name__})")
    return bool(value)


def int_arg(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int if it is an integer (Python or numpy, not a bool) >= ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def sensor_config(
    width: int,
    height: int,
    exposure_s: float,
    bayer: bool,
    aps_noise: bool,
    dvs_noise: bool,
    device_seed: int,
    sensor_overrides: dict | None,
) -> Davis346Config:
    """The camera configuration from the env's plain kwargs.

    ``sensor_overrides`` is a JSON-like dict ``{"aps": {...}, "dvs": {...}}`` of
    :class:`~evla_sim.sensors.ApsConfig` / :class:`~evla_sim.sensors.DvsConfig` fields.
    """
    if sensor_overrides is not None and not (
        isinstance(sensor_overrides, Mapping) and all(isinstance(v, Mapping) for v in sensor_overrides.values())
    ):
        raise ValueError(
            f'sensor_overrides must be None or a dict {{"aps": {{...}}, "dvs": {{...}}}} of dicts; got {sensor_overrides!r}'
        )
    overrides = dict(sensor_overrides or {})
    unknown = set(overrides) - {"aps", "dvs"}
    if unknown:
        raise ValueError(f"sensor_overrides keys must be 'aps' and/or 'dvs'; got {sorted(unknown)}")

    def build(cls, base: dict, extra: dict):
        fields = {f.name for f in dataclasses.fields(cls)}
        bad = set(extra) - fields
        if bad:
            raise ValueError(f"unknown {cls.__name__} field(s) {sorted(bad)}; known: {sorted(fields)}")
        return cls(**{**base, **extra})

    aps = build(
        ApsConfig,
        {"exposure_s": exposure_s, "noise": aps_noise, "fixed_pattern_noise": aps_noise},
        overrides.get("aps", {}),
    )
    dvs = build(DvsConfig, {"noise": dvs_noise}, overrides.get("dvs", {}))
    return Davis346Config(width=width, height=height, bayer=bayer, aps=aps, dvs=dvs, device_seed=device_seed)
