"""One dataset's rows of the training cache (:mod:`evla_sim.train.cache`): its APS frames
decoded once per episode in time order, its event input rebuilt from the raw-event side files,
the dark twins of both where the config uses them, the action chunks, and each frame's
instruction for a policy conditioned on them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from evla_sim.data.features import ACTION_KEY, EVENTS_INDEX_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.data.integrity import DatasetError
from evla_sim.events.spec import EventFrameBuilder
from evla_sim.policies.evla.configuration_evla import EVENT_FRAME_KEY, OVERLAY_KEY
from evla_sim.policies.evla.processor_evla import observation_to_model_frames
from evla_sim.robot import step_time_us
from evla_sim.train.dark_frames import channels_first

VIDEO_BLOCK = 64
"""Frames decoded per ``decode_video_frames`` call (bounds memory on long episodes)."""


def episode_frames(ds, episode: int, n: int) -> np.ndarray:
    """Episode ``episode``'s APS frames, (n, H, W, 3) uint8, decoded in time order."""
    from lerobot.datasets.video_utils import decode_video_frames

    ep = ds.meta.episodes[episode]
    start = ep[f"videos/{IMAGE_KEY}/from_timestamp"]
    path = ds.root / ds.meta.get_video_file_path(episode, IMAGE_KEY)
    times = [start + i / ds.fps for i in range(n)]
    blocks = [
        decode_video_frames(path, times[a : a + VIDEO_BLOCK], ds.tolerance_s, ds._video_backend, return_uint8=True)
        for a in range(0, n, VIDEO_BLOCK)
    ]
    return torch.cat(blocks).permute(0, 2, 3, 1).numpy()


def action_chunks(actions: np.ndarray, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, chunk, 6) chunks of one episode's (n, 6) actions and the (n, chunk) pad mask."""
    n = len(actions)
    idx = np.arange(n)[:, None] + np.arange(chunk)[None, :]
    return actions[np.minimum(idx, n - 1)], idx >= n


def write_episode_rows(
    ds, recording, table, store, config, images, row0, episode, dark=None, dark_events=None, bar=None
) -> int:
    """Write episode ``episode`` of one dataset's ``table`` into the cache's image arrays at rows
    ``row0 + i`` (``i``: the row in ``table``): its model inputs, its event input rebuilt from its
    raw events (``store``) with its own colour filter, and with ``dark`` (:class:`DarkFrames`)
    each frame's dark twin, with ``dark_events`` (:class:`DarkEvents`) its event frame's. Each
    episode draws from its own generators, so episodes may be written in any order or process.
    Returns the episode's frame count."""
    bayer = bool(recording["settings"]["bayer"])
    spec = config.event_frame_spec
    keys = list(config.image_keys)
    rows = np.flatnonzero(table["episode_index"] == episode)
    rows = rows[np.argsort(table["frame_index"][rows])]
    aps = episode_frames(ds, int(episode), len(rows))
    events = store.episode(int(episode)) if spec is not None else None
    builder = None
    dark_rng = None if dark is None else dark.episode_rng(int(episode))
    events_rng = None if dark_events is None else dark_events.episode_rng(int(episode))
    start_us = step_time_us(int(table["frame_index"][rows[0]]))
    if spec is not None:
        builder = EventFrameBuilder(spec, aps.shape[1], aps.shape[2], bayer)
        builder.reset()
    for j, row in enumerate(rows):
        obs = {"image": aps[j], "state": table[STATE_KEY][row]}
        if builder is not None:
            a, b = (int(v) for v in table[EVENTS_INDEX_KEY][row])
            builder.append(np.asarray(events[a:b]))
            t_us = step_time_us(int(table["frame_index"][row]))
            if OVERLAY_KEY in keys:
                obs["overlay"] = builder.overlay(aps[j], t_us)
            if EVENT_FRAME_KEY in keys:
                obs["event_frame"] = builder.frame(t_us)
        frames = observation_to_model_frames(obs, config)
        for k in keys:
            images[k][row0 + row] = channels_first(frames[k])
        if dark is not None:  # for overlay fusion the same events over the dark frame
            paint = (lambda image, t=t_us: builder.overlay(image, t)) if OVERLAY_KEY in keys else None
            dark.write(row0 + row, obs, int(episode), dark_rng, paint)
        if dark_events is not None:  # the lux of the dark frame just written (None: no camera)
            source = None if dark.camera is None else dark.source_lux(int(episode))
            dark_events.write(row0 + row, obs, builder, t_us, start_us, source, dark.last_lux, events_rng)
        if bar is not None:
            bar.update(1)
    return len(rows)


def write_action_rows(table, config, action_all, pad_all, row0) -> None:
    """Write one dataset's action chunks and pad masks at rows ``row0 + i``."""
    for episode in np.unique(table["episode_index"]):
        rows = np.flatnonzero(table["episode_index"] == episode)
        rows = rows[np.argsort(table["frame_index"][rows])]
        chunks, pads = action_chunks(np.asarray(table[ACTION_KEY][rows], np.float32), config.chunk_size)
        action_all[row0 + rows], pad_all[row0 + rows] = chunks, pads


def write_dataset_rows(
    ds, recording, table, store, config, images, action_all, pad_all, row0, bar, dark=None, dark_events=None
) -> None:
    """Write one dataset's rows in this process: every episode's (:func:`write_episode_rows`)
    in order, and the action chunks (:func:`write_action_rows`)."""
    for episode in np.unique(table["episode_index"]):
        write_episode_rows(ds, recording, table, store, config, images, row0, int(episode), dark, dark_events, bar)
    write_action_rows(table, config, action_all, pad_all, row0)


def frame_tasks(root: Path, ds, table: dict, tasks: list[str]) -> np.ndarray:
    """(n,) int16: each frame of one dataset's ``table`` (with its ``task_index`` column) as the
    index of its instruction in ``tasks``; DatasetError naming the dataset and each instruction
    that ``tasks`` (``EvlaConfig.tasks``) lacks."""
    meta = ds.meta.tasks
    names = [] if meta is None else [str(meta.iloc[i].name) for i in range(len(meta))]
    local = np.asarray(table["task_index"], np.int64)
    if local.size and (local.min() < 0 or local.max() >= len(names)):
        raise DatasetError(f"dataset {str(root)!r} has task indices without an entry in meta/tasks.parquet")
    lookup = {t: i for i, t in enumerate(tasks)}
    missing = sorted({names[i] for i in np.unique(local) if names[i] not in lookup})
    if missing:
        raise DatasetError(
            f"dataset {str(root)!r} has frames of the instructions {missing}, which the policy's tasks {tasks} "
            "(EvlaConfig.tasks) do not list"
        )
    return np.array([lookup.get(t, -1) for t in names], np.int16)[local]
