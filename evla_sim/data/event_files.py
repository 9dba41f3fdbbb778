"""Raw DVS events of a recorded episode: one side file per episode next to the LeRobot dataset.

LeRobot has no variable-length feature, so each episode's events live in
``ROOT/events/chunk-CCC/episode_EEEEEE.npy``: a NumPy array of
:data:`~evla_sim.events.EVENT_DTYPE` (x, y uint16 pixels; t int64 microseconds since the
episode's reset; p int8 +1/-1), sorted by time. Frame ``i`` of the episode stores
``events_index = [start, stop)``: the events of the control step that ended at that
frame. ``.npy`` keeps them exact and lets a loader memory-map one episode and slice it.

LeRobot's own dataset edit and merge tools do not know about these files;
:mod:`evla_sim.data.attach_events` (``evla-record attach-events``) re-attaches them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evla_sim.data.features import EVENTS_INDEX_KEY
from evla_sim.events.types import EVENT_DTYPE, validate_events
from evla_sim.records import atomic_file

EVENTS_DIR = "events"
CHUNK_SIZE = 1000
"""Episodes per chunk folder (LeRobot's default chunk size)."""


def episode_events_path(root: str | Path, episode_index: int) -> Path:
    """Where episode ``episode_index``'s events live under dataset root ``root``."""
    if isinstance(episode_index, bool) or not isinstance(episode_index, (int, np.integer)) or episode_index < 0:
        raise ValueError(f"episode_index must be an integer >= 0; got {episode_index!r}")
    chunk = int(episode_index) // CHUNK_SIZE
    return Path(root) / EVENTS_DIR / f"chunk-{chunk:03d}" / f"episode_{int(episode_index):06d}.npy"


def write_episode_events(root: str | Path, episode_index: int, events: np.ndarray) -> Path:
    """Write an episode's time-sorted events (atomically: readers never see a partial file)."""
    events = np.asarray(events)
    validate_events(events)
    path = episode_events_path(root, episode_index)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as f:
        np.save(f, np.ascontiguousarray(events, dtype=EVENT_DTYPE), allow_pickle=False)
    return path


def read_episode_events(root: str | Path, episode_index: int, mmap: bool = True) -> np.ndarray:
    """All events of an episode (memory-mapped read-only by default)."""
    path = episode_events_path(root, episode_index)
    if not path.exists():
        raise FileNotFoundError(f"no raw-event file for episode {episode_index} at {path}")
    events = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    if events.dtype != EVENT_DTYPE:
        raise ValueError(f"{path} holds dtype {events.dtype}, not the event dtype {EVENT_DTYPE}")
    return events


class EventStore:
    """Raw events of a recorded dataset, by episode or by LeRobot item.

    store = EventStore(dataset.root)
    item = dataset[i]
    step_events = store.for_item(item)           # this frame's control step
    history = store.until_item(item)             # everything up to this frame (for windows)
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self._open: dict[int, np.ndarray] = {}

    def episode(self, episode_index: int) -> np.ndarray:
        """All of an episode's events (memory-mapped; the maps are kept open)."""
        episode_index = int(episode_index)
        if episode_index not in self._open:
            self._open[episode_index] = read_episode_events(self.root, episode_index)
        return self._open[episode_index]

    @staticmethod
    def _start_stop(item) -> tuple[int, int, int]:
        start, stop = (int(v) for v in np.asarray(item[EVENTS_INDEX_KEY]).reshape(-1)[:2])
        return int(np.asarray(item["episode_index"]).reshape(-1)[0]), start, stop

    def for_item(self, item) -> np.ndarray:
        """The events of a dataset item's control step (a dict with ``episode_index`` and
        ``events_index``, e.g. ``dataset[i]``)."""
        episode, start, stop = self._start_stop(item)
        return np.array(self.episode(episode)[start:stop])

    def until_item(self, item) -> np.ndarray:
        """Every event of the item's episode up to the end of its control step."""
        episode, _, stop = self._start_stop(item)
        return np.array(self.episode(episode)[:stop])
