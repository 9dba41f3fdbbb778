"""The one structured event dtype used across evla-sim.

Every event stream in the project (the simulated DVS, datasets, policies, the real DAVIS346 driver)
is a 1-D numpy structured array of :data:`EVENT_DTYPE`:

- ``x``: column, uint16, 0 <= x < width (pixels)
- ``y``: row, uint16, 0 <= y < height (pixels)
- ``t``: timestamp, int64, microseconds
- ``p``: polarity, int8, +1 (ON, brightness increased) or -1 (OFF)

Streams are sorted by ``t`` (non-decreasing). The field names match tonic's.
"""

from __future__ import annotations

import numpy as np

EVENT_DTYPE = np.dtype([("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])


def empty_events() -> np.ndarray:
    """An empty event array of :data:`EVENT_DTYPE`."""
    return np.empty(0, dtype=EVENT_DTYPE)


def make_events(x, y, t, p) -> np.ndarray:
    """Pack equal-length x, y, t (microseconds), p (+-1) sequences into an event array.

    The result is not sorted; call :func:`sort_events` if the inputs are not in time order.
    """
    x, y, t, p = (np.asarray(a) for a in (x, y, t, p))
    n = x.shape[0]
    if not (y.shape == t.shape == p.shape == x.shape == (n,)):
        raise ValueError(
            f"x, y, t, p must be 1-D and of equal length; got shapes "
            f"{x.shape}, {y.shape}, {t.shape}, {p.shape}"
        )
    events = np.empty(n, dtype=EVENT_DTYPE)
    events["x"], events["y"], events["t"], events["p"] = x, y, t, p
    return events


def sort_events(events: np.ndarray) -> np.ndarray:
    """Return a copy sorted by timestamp (stable: equal times keep their order)."""
    return events[np.argsort(events["t"], kind="stable")]


def validate_events(events: np.ndarray, width: int | None = None, height: int | None = None) -> None:
    """Raise ValueError naming the problem if ``events`` is not a valid event stream.

    Checks the dtype, 1-D shape, polarities in {-1, +1}, non-decreasing timestamps and, when
    ``width``/``height`` are given, that coordinates lie on the sensor.
    """
    if not isinstance(events, np.ndarray) or events.dtype != EVENT_DTYPE:
        got = getattr(events, "dtype", type(events).__name__)
        raise ValueError(f"events must be a numpy array of dtype {EVENT_DTYPE}; got {got}")
    if events.ndim != 1:
        raise ValueError(f"events must be 1-D; got shape {events.shape}")
    if events.size == 0:
        return
    bad_p = np.flatnonzero(np.abs(events["p"].astype(np.int16)) != 1)
    if bad_p.size:
        raise ValueError(f"event {bad_p[0]} has polarity {events['p'][bad_p[0]]}; expected +1 or -1")
    back = np.flatnonzero(np.diff(events["t"]) < 0)
    if back.size:
        i = back[0]
        raise ValueError(
            f"event timestamps go backwards at index {i + 1}: "
            f"t={events['t'][i + 1]} us after t={events['t'][i]} us"
        )
    for name, limit in (("x", width), ("y", height)):
        if limit is not None:
            out = np.flatnonzero(events[name] >= limit)
            if out.size:
                raise ValueError(
                    f"event {out[0]} has {name}={events[name][out[0]]}, outside the sensor "
                    f"(must be < {limit})"
                )
