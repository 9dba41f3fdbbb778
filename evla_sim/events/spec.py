"""The event-frame spec: the one definition of which event frame a policy sees.

A policy that reads events sees, at every control step, one dense frame built from the DVS
stream: a window of events ending at the step's time (paper Eq. 2 and Tab. 4), turned into a
representation (Eq. 3 and Tab. S4), optionally demosaicked through the colour DAVIS346's RGGB
filter, and (for overlay fusion, Eqs. 4-5) painted over the APS frame with one colour per
polarity. :class:`EventFrameSpec` fixes all of that in one frozen, JSON-serialisable value. It is
stored in dataset metadata, in every benchmark results row and in policy recipes and
checkpoints; :class:`EventFrameBuilder` is the only code that turns raw events into that frame,
the same in recording, training, scoring and on the real robot.

    spec = EventFrameSpec(window="recent_count", window_size=2000, representation="count")
    builder = EventFrameBuilder(spec, height=260, width=346, bayer=True)
    builder.append(obs["events"])           # every control step, in time order
    frame = builder.frame(t_us)             # (260, 346, 3) uint8, what the policy sees
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from evla_sim.events.overlay import OFF_COLOR, ON_COLOR, overlay
from evla_sim.events.representations import REPRESENTATIONS, representation_frame, to_uint8
from evla_sim.events.windows import WINDOW_KINDS, EventBuffer, EventWindow, window_from_spec
from evla_sim.values import is_integer

DEMOSAIC_REPRESENTATIONS = ("count", "polarity_sum")
"""Representations that are single-plane images and can go through the RGGB demosaic; the
time surface and voxel grid use their three channels for polarity or time bins instead."""


def _colour(name: str, value) -> tuple[int, int, int]:
    if (
        not isinstance(value, (tuple, list))
        or len(value) != 3
        or not all(is_integer(c) and 0 <= c <= 255 for c in value)
    ):
        raise ValueError(f"{name} must be three integers in 0..255 (RGB); got {value!r}")
    return tuple(int(c) for c in value)


@dataclass(frozen=True)
class EventFrameSpec:
    """Which event frame a policy sees (see the module docstring).

    Args:
        window: ``"recent_count"`` (the newest ``window_size`` events up to the frame's time:
            the paper's Eq. 2 and default), ``"fixed_count"`` (the last complete slice of
            ``window_size`` consecutive events) or ``"fixed_duration"`` (the events of the last
            ``window_size`` microseconds); see :mod:`evla_sim.events.windows`.
        window_size: events (count windows) or microseconds (``fixed_duration``); the paper's
            default is 2000 events.
        representation: one of :data:`~evla_sim.events.REPRESENTATIONS`; ``"count"`` is the
            paper's polarity-agnostic count frame (Eq. 3), min-max normalised.
        demosaic: demosaic the frame through the RGGB filter (Eq. 3's D), for ``count`` and
            ``polarity_sum`` only. None (the default) means "exactly when the sensor has the
            colour filter"; :meth:`resolve` turns it into True or False for a given sensor, and
            the resolved value is what datasets and results store.
        overlay_on_rgb, overlay_off_rgb: the polarity colours c(p) of overlay fusion (Eq. 5),
            RGB 0..255; ON blue and OFF red by default.
    """

    window: str = "recent_count"
    window_size: int = 2000
    representation: str = "count"
    demosaic: bool | None = None
    overlay_on_rgb: tuple[int, int, int] = ON_COLOR
    overlay_off_rgb: tuple[int, int, int] = OFF_COLOR

    def __post_init__(self):
        if self.window not in WINDOW_KINDS:
            raise ValueError(f"event window must be one of {WINDOW_KINDS}; got {self.window!r}")
        if not is_integer(self.window_size) or self.window_size <= 0:
            unit = "microseconds" if self.window == "fixed_duration" else "events"
            raise ValueError(f"window_size must be a positive integer ({unit}); got {self.window_size!r}")
        if self.representation not in REPRESENTATIONS:
            raise ValueError(f"representation must be one of {REPRESENTATIONS}; got {self.representation!r}")
        if self.demosaic is not None and not isinstance(self.demosaic, (bool, np.bool_)):
            raise ValueError(f"demosaic must be True, False or None (follow the sensor); got {self.demosaic!r}")
        if self.demosaic and self.representation not in DEMOSAIC_REPRESENTATIONS:
            raise ValueError(
                f"demosaic=True applies to {DEMOSAIC_REPRESENTATIONS} only; representation is {self.representation!r}"
            )
        object.__setattr__(self, "window_size", int(self.window_size))
        if self.demosaic is not None:
            object.__setattr__(self, "demosaic", bool(self.demosaic))
        object.__setattr__(self, "overlay_on_rgb", _colour("overlay_on_rgb", self.overlay_on_rgb))
        object.__setattr__(self, "overlay_off_rgb", _colour("overlay_off_rgb", self.overlay_off_rgb))

    # --- (de)serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (colours as lists), the form stored in metadata and results."""
        d = dataclasses.asdict(self)
        d["overlay_on_rgb"], d["overlay_off_rgb"] = list(self.overlay_on_rgb), list(self.overlay_off_rgb)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EventFrameSpec:
        """The inverse of :meth:`to_dict`; missing fields take their defaults, unknown fields
        are an error naming them."""
        if not isinstance(data, Mapping):
            raise ValueError(f"an event-frame spec must be a JSON object; got {data!r}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown event-frame spec field(s) {unknown}; known: {sorted(known)}")
        return cls(**dict(data))

    def replace(self, **changes) -> EventFrameSpec:
        """A copy with ``changes`` applied (validated; unknown fields are an error)."""
        return self.from_dict({**self.to_dict(), **changes})

    # --- use -----------------------------------------------------------------------------------
    def resolve(self, bayer: bool) -> EventFrameSpec:
        """This spec for a sensor with (``bayer=True``) or without the RGGB colour filter:
        ``demosaic=None`` becomes whether to demosaic (only for the single-plane
        representations). Demosaicking a monochrome sensor's frame is an error."""
        if self.demosaic and not bayer:
            raise ValueError(
                "the event-frame spec asks for demosaic=True but the sensor has no colour filter (bayer=False)"
            )
        if self.demosaic is not None:
            return self
        return dataclasses.replace(self, demosaic=bool(bayer) and self.representation in DEMOSAIC_REPRESENTATIONS)

    def make_window(self) -> EventWindow:
        """The window object (:mod:`evla_sim.events.windows`)."""
        return window_from_spec(self.window, self.window_size)

    def describe(self) -> str:
        """One line for tables and metadata, e.g. ``count of the newest 2000 events, demosaicked``."""
        if self.window == "recent_count":
            what = f"newest {self.window_size} events"
        elif self.window == "fixed_count":
            what = f"last complete slice of {self.window_size} events"
        else:
            what = f"events of the last {self.window_size / 1000:g} ms"
        extra = {True: ", demosaicked (RGGB)", False: "", None: ", demosaicked if the sensor is colour"}
        return f"{self.representation} of the {what}{extra[self.demosaic]}"


class EventFrameBuilder:
    """Builds a spec's event frame step by step from the raw event stream (one per episode).

    Holds a bounded :class:`~evla_sim.events.EventBuffer` sized for the spec's window. Call
    :meth:`reset` at each episode start, :meth:`append` with every control step's events (time
    order), then :meth:`frame` for the step's time.

    Args:
        spec: the :class:`EventFrameSpec`; resolved against ``bayer`` (``self.spec`` is the
            resolved one, the value to store).
        height, width: sensor size in pixels.
        bayer: whether the sensor has the RGGB colour filter.
    """

    def __init__(self, spec: EventFrameSpec, height: int, width: int, bayer: bool):
        self.spec = spec.resolve(bayer)
        self.height, self.width = int(height), int(width)
        self.window = self.spec.make_window()
        self.buffer = EventBuffer([self.window])

    def reset(self) -> None:
        """Forget every event (a new episode)."""
        self.buffer.reset()

    def append(self, events: np.ndarray) -> None:
        """Add a control step's time-sorted events."""
        self.buffer.append(np.asarray(events).view(np.ndarray))

    def window_events(self, t_us: int) -> np.ndarray:
        """The raw events of the window ending at ``t_us`` (microseconds)."""
        return self.buffer.select(self.window, int(t_us))

    def frame(self, t_us: int) -> np.ndarray:
        """The event frame at ``t_us``: (H, W, 3) uint8, the representation's [0, 1] image
        rounded to 8 bits. uint8 is the form datasets store (lossless PNG), so a policy sees the
        same values when it is trained and when it is scored."""
        return self._render(self.window_events(t_us), t_us)

    def frame_with(self, extra: np.ndarray, t_us: int) -> np.ndarray:
        """The event frame at ``t_us`` had the stream also held the time-sorted events ``extra``
        (e.g. the shot noise of a darker scene, :mod:`evla_sim.sensors.relight_events`): the
        spec's window applied to the union, then :meth:`frame`'s representation. For a
        ``"recent_count"`` window ``extra`` needs only its newest ``window_size`` events before
        ``t_us``, for ``"fixed_duration"`` those of the window's span. ``"fixed_count"`` windows
        (slices counted from the stream's first event, which extra events would renumber) raise
        ValueError."""
        if self.spec.window == "fixed_count":
            raise ValueError("frame_with: a 'fixed_count' window cannot take extra events (its slices are numbered)")
        merged = np.concatenate([self.window_events(t_us), np.asarray(extra).view(np.ndarray)])
        merged = merged[np.argsort(merged["t"], kind="stable")]
        return self._render(self.window.select(merged, int(t_us)), t_us)

    def _render(self, events: np.ndarray, t_us: int) -> np.ndarray:
        s = self.spec
        frame = representation_frame(
            s.representation, events, self.height, self.width, int(t_us), bayer=bool(s.demosaic)
        )
        return to_uint8(frame)

    def overlay(self, image: np.ndarray, t_us: int) -> np.ndarray:
        """The window's events painted over the APS ``image`` in the spec's polarity colours
        (overlay fusion, Eqs. 4-5): (H, W, 3) uint8."""
        return overlay(image, self.window_events(t_us), self.spec.overlay_on_rgb, self.spec.overlay_off_rgb)
