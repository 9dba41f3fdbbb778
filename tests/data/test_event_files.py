"""Raw-event side files: exact round trips, the frame index, errors."""

import numpy as np
import pytest

from evla_sim.data.event_files import (
    EventStore,
    episode_events_path,
    read_episode_events,
    write_episode_events,
)
from evla_sim.events import EVENT_DTYPE, make_events


def _events(n, rng):
    t = np.sort(rng.integers(0, 10_000_000, n))
    return make_events(rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.choice([-1, 1], n))


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    events = _events(50_000, rng)
    path = write_episode_events(tmp_path, 1234, events)
    assert path == tmp_path / "events" / "chunk-001" / "episode_001234.npy"
    back = read_episode_events(tmp_path, 1234)
    assert back.dtype == EVENT_DTYPE and back.tobytes() == events.tobytes()
    assert not list(path.parent.glob(".*.tmp"))  # the temporary file was renamed away
    empty = write_episode_events(tmp_path, 0, events[:0])
    assert read_episode_events(tmp_path, 0, mmap=False).size == 0 and empty.exists()


def test_store_slices_by_frame_index(tmp_path):
    rng = np.random.default_rng(1)
    counts = [0, 5, 0, 17, 3]
    events = _events(sum(counts), rng)
    write_episode_events(tmp_path, 7, events)
    stop = np.cumsum(counts)
    index = np.column_stack([stop - counts, stop])  # as the recorder writes it, frame by frame
    assert index.tolist() == [[0, 0], [0, 5], [5, 5], [5, 22], [22, 25]]
    store = EventStore(tmp_path)
    for i, (start, stop) in enumerate(index):
        item = {"episode_index": np.int64(7), "events_index": np.array([start, stop])}
        assert store.for_item(item).tobytes() == events[start:stop].tobytes()
        assert store.until_item(item).tobytes() == events[:stop].tobytes()


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="episode_index must be an integer >= 0; got -1"):
        episode_events_path(tmp_path, -1)
    with pytest.raises(FileNotFoundError, match="no raw-event file for episode 3"):
        read_episode_events(tmp_path, 3)
    with pytest.raises(ValueError, match="events must be a numpy array of dtype"):
        write_episode_events(tmp_path, 0, np.zeros(4))
    backwards = make_events([1, 2], [1, 2], [10, 5], [1, 1])
    with pytest.raises(ValueError, match="backwards"):
        write_episode_events(tmp_path, 0, backwards)
    assert not (tmp_path / "events").exists() or not list((tmp_path / "events").rglob("*.npy"))
