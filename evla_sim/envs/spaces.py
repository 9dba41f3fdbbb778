"""A Gymnasium space for variable-length DVS event arrays."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from evla_sim.events.types import EVENT_DTYPE


class EventArray(np.ndarray):
    """The events of an observation: a plain structured array of ``EVENT_DTYPE`` (a view, no
    copy), except that ``np.isclose``/``np.allclose`` compare it event by event (x, y, p exactly,
    t within ``atol`` microseconds). Numpy has no closeness for structured dtypes, and
    Gymnasium's env checker compares observations with ``np.allclose``."""

    def __array_function__(self, func, types, args, kwargs):
        if func is np.isclose or func is np.allclose:
            a, b = (np.asarray(v).view(np.ndarray) for v in args[:2])
            atol = float(kwargs.get("atol", 0.0))
            if a.dtype != EVENT_DTYPE or b.dtype != EVENT_DTYPE:
                return NotImplemented
            if a.shape != b.shape:
                return False if func is np.allclose else np.zeros(0, bool)
            close = (a["x"] == b["x"]) & (a["y"] == b["y"]) & (a["p"] == b["p"]) & (np.abs(a["t"] - b["t"]) <= atol)
            return bool(close.all()) if func is np.allclose else close
        return super().__array_function__(func, types, args, kwargs)


class EventSpace(gym.Space):
    """Any number of events of :data:`~evla_sim.events.EVENT_DTYPE` on a width x height sensor,
    sorted by time (``t`` in microseconds).

    Gymnasium batches it as a ``Tuple`` of event arrays (a custom space), so a vector env of
    evla-sim needs ``AsyncVectorEnv(..., shared_memory=False)``: events have no fixed size.
    """

    def __init__(self, width: int, height: int, max_sample_events: int = 64, seed=None):
        self.width, self.height = int(width), int(height)
        self.max_sample_events = int(max_sample_events)
        super().__init__(shape=None, dtype=EVENT_DTYPE, seed=seed)

    @property
    def is_np_flattenable(self) -> bool:
        return False

    def sample(self, mask: Any = None, probability: Any = None) -> np.ndarray:
        """Random sorted events (up to ``max_sample_events``) from the space's generator."""
        n = int(self.np_random.integers(0, self.max_sample_events + 1))
        events = np.empty(n, dtype=EVENT_DTYPE)
        events["x"] = self.np_random.integers(0, self.width, n)
        events["y"] = self.np_random.integers(0, self.height, n)
        events["t"] = np.sort(self.np_random.integers(0, 1_000_000, n))
        events["p"] = self.np_random.choice(np.array([-1, 1], np.int8), n)
        return events

    def contains(self, x: Any) -> bool:
        return (
            isinstance(x, np.ndarray)
            and x.dtype == EVENT_DTYPE
            and x.ndim == 1
            and bool(np.all(x["x"] < self.width))
            and bool(np.all(x["y"] < self.height))
            and bool(np.all(np.abs(x["p"]) == 1))
            and bool(np.all(np.diff(x["t"]) >= 0))
        )

    def __repr__(self) -> str:
        return f"EventSpace({self.width}x{self.height}, dtype={EVENT_DTYPE})"

    def __eq__(self, other: Any) -> bool:
        return isinstance(other, EventSpace) and (other.width, other.height) == (self.width, self.height)

    def to_jsonable(self, sample_n):
        return [s.tolist() for s in sample_n]

    def from_jsonable(self, sample_n):
        return [np.array([tuple(e) for e in s], dtype=EVENT_DTYPE) for s in sample_n]
