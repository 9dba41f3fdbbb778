"""The training cache's episodes built by a pool of worker processes (:mod:`evla_sim.train.cache`,
``workers > 1``): each worker opens the cache's half-written arrays as shared memory maps and
writes whole episodes into the rows they own (:func:`~evla_sim.train.cache_rows.write_episode_rows`).
Every episode draws from its own generators, so the arrays are bit for bit those of the
in-process build; the dark frames' and dark events' statistics come back to the parent, which
keeps them in episode order for the manifest.

Processes start by ``spawn`` (a fresh interpreter: no state inherited from a parent that already
ran torch's or OpenMP's threads), each with one torch thread.
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from evla_sim.data.event_files import EventStore
from evla_sim.data.features import ACTION_KEY, EVENTS_INDEX_KEY, STATE_KEY
from evla_sim.features import DARK_EVENTS_KEY, DARK_IMAGE_KEY
from evla_sim.train.cache_rows import write_episode_rows
from evla_sim.train.dark_frames import DarkEvents, DarkFrames, dark_frame_source

MIN_FRAMES_PER_WORKER = 2000
"""Below this many frames per worker the cache is built in-process: starting a worker (a fresh
interpreter importing LeRobot) costs seconds, building 2,000 frames ~20-30 s on one core."""


def cache_workers(workers: int | None, frames: int) -> int:
    """The number of processes that build a cache of ``frames`` frames: ``workers`` when given
    (a positive integer; ValueError naming it otherwise), else one per CPU core but at least
    :data:`MIN_FRAMES_PER_WORKER` frames each."""
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer or None; got {workers!r}")
        return workers
    return max(1, min(os.cpu_count() or 1, frames // MIN_FRAMES_PER_WORKER))


_WORKER: dict = {}
"""The worker process's state: the config, the arrays, and each dataset once opened."""


def _init(folder: str, config, keys: list[str], dark: bool, dark_events: bool) -> None:
    import torch

    torch.set_num_threads(1)

    def load(name):
        return np.load(Path(folder) / f"{name}.npy", mmap_mode="r+", allow_pickle=False)

    _WORKER.clear()
    _WORKER.update(
        config=config,
        images={k: load(k) for k in keys},
        dark=load(DARK_IMAGE_KEY) if dark else None,
        dark_events=load(DARK_EVENTS_KEY) if dark_events else None,
        datasets={},
    )


def _dataset(root: str, recording: dict, position: int) -> dict:
    """The worker's opened dataset ``root`` (its LeRobotDataset, table, raw events, dark-frame source)."""
    from evla_sim.train.cache import open_dataset

    opened = _WORKER["datasets"].get(root)
    if opened is None:
        ds = open_dataset(Path(root), recording)
        columns = [EVENTS_INDEX_KEY, STATE_KEY, ACTION_KEY, "episode_index", "frame_index"]
        opened = {
            "ds": ds,
            "table": ds.hf_dataset.select_columns(columns).with_format("numpy")[:],
            "store": EventStore(Path(root)),
            "source": None if _WORKER["dark"] is None else dark_frame_source(Path(root), recording),
        }
        _WORKER["datasets"][root] = opened
    return opened


def _episode(root: str, recording: dict, position: int, episode: int, row0: int) -> tuple[int, list, list]:
    """Write one episode; returns its frame count and its dark frames' lux and dark events' counts."""
    config, opened = _WORKER["config"], _dataset(root, recording, position)
    source = opened["source"]
    dark = None if source is None else DarkFrames(_WORKER["dark"], config, *source, position)
    dark_events = None
    if _WORKER["dark_events"] is not None:
        dark_events = DarkEvents(_WORKER["dark_events"], config, source[0], position)
    images = _WORKER["images"]
    n = write_episode_rows(
        opened["ds"], recording, opened["table"], opened["store"], config, images, row0, episode, dark, dark_events
    )
    for array in (*images.values(), _WORKER["dark"], _WORKER["dark_events"]):
        if array is not None:
            array.flush()
    return n, [] if dark is None else dark.drawn_lux, [] if dark_events is None else dark_events.added


def write_episodes_in_pool(
    folder: Path, config, keys: list[str], jobs: list[tuple], workers: int, bar, dark: list, dark_events: list
) -> None:
    """Write every job's episode with ``workers`` processes into the arrays in ``folder``.

    Args:
        jobs: (dataset root, its recording, its position, episode, its first cache row) each.
        bar: a tqdm bar, advanced by each episode's frames as it finishes.
        dark, dark_events: per dataset position, the parent's :class:`DarkFrames` /
            :class:`DarkEvents` (or None), given the workers' statistics in episode order.
    """
    context = multiprocessing.get_context("spawn")
    init = (
        str(folder),
        config,
        keys,
        dark and any(d is not None for d in dark),
        any(d is not None for d in dark_events),
    )
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_init, initargs=init) as pool:
        futures = [
            pool.submit(_episode, str(root), recording, position, episode, row0)
            for root, recording, position, episode, row0 in jobs
        ]
        for job, future in zip(jobs, futures):
            n, drawn, added = future.result()
            position = job[2]
            if dark[position] is not None:
                dark[position].drawn_lux.extend(drawn)
            if dark_events[position] is not None:
                dark_events[position].added.extend(added)
            bar.update(n)
