"""The one-time training cache: one or more ``evla-record`` datasets decoded once at the
policy's input resolution, as memory-mapped uint8 arrays.

Why: LeRobot's ``LeRobotDataset`` with a 40-step ``delta_timestamps`` decodes every column of
all 40 rows per item (here 40 event PNGs per item, ~12-25 items/s on two cores), which would
starve the model. This module reads only the columns it needs
(``hf_dataset.select_columns``), decodes each episode's APS video once in time order
(LeRobot's ``decode_video_frames``), rebuilds the event input from the raw-event side files
with :class:`~evla_sim.events.EventFrameBuilder` exactly as
:mod:`evla_sim.policies.evla.rollout_policy` does in the env, and passes every frame through
:func:`~evla_sim.policies.evla.processor_evla.observation_to_model_frames` (the uint8 stage
of the env path's ``observation_to_model_input``), stored as uint8 and converted to float once,
when a batch is loaded (the same ``uint8 / 255`` as in the env).

Layout of a cache folder (``CACHE_ROOT/<key>/``, ``key`` = the first 16 hex digits of the
manifest hash):

* ``manifest.json``: the hash, what it covers (each dataset's files: relative paths, sizes and
  modification times; the input settings: fusion, image size, event-frame spec, enhancement,
  chunk size), frame and episode counts per dataset, and the statistics of state and action
  (the datasets' own, pooled by frame count when there are several);
* ``<image key>.npy``: (N, 3, H, W) uint8, one per ``config.image_keys``;
* ``observation.images.wrist_dark.npy`` (``DARK_IMAGE_KEY``), adapter fusion with
  ``image_dropout > 0`` only: (N, 3, H, W) uint8, each frame's dark twin for image dropout (see
  :mod:`evla_sim.train.dark_frames`); the manifest's ``dark_frames`` says how each dataset's were made;
* ``observation.images.wrist_events_dark.npy`` (``DARK_EVENTS_KEY``), with ``dark_events`` too:
  (N, 3, H, W) uint8, each event frame at its dark frame's lux (:mod:`evla_sim.train.dark_frames`);
* ``task.npy`` (N,) int16, with ``EvlaConfig.tasks`` only: each frame's instruction as its
  index in the manifest's ``tasks`` (the config's list);
* ``state.npy`` (N, 6) float32, ``action.npy`` (N, chunk, 6) float32 (LeRobot SO100 units,
  not normalised), ``action_is_pad.npy`` (N, chunk) bool (True past the episode's end, where
  the chunk repeats the last action, as LeRobot pads), ``episode_index.npy`` (N,) int64: the
  episode's index in its dataset plus the episode counts of the datasets before it, so episodes
  of different datasets stay apart (the first dataset keeps its own indices).

Several datasets (for example one per illuminance, recorded side by side, or sim and real
recordings) are concatenated in the order given; each keeps its own sensor settings (colour
filter, resolution), and its event input is rebuilt from its own raw events.

A cache is written into a temporary folder and renamed into place, so a killed build leaves
no half cache; a changed dataset or setting gives another key and so a new build.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from evla_sim.data.attach_events import edited_dataset_hint
from evla_sim.data.event_files import EventStore
from evla_sim.data.features import ACTION_KEY, EVENTS_INDEX_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.data.integrity import DatasetError, dataset_problems
from evla_sim.data.metadata import format_problem, metadata_path
from evla_sim.data.writer import video_backend
from evla_sim.events.spec import EventFrameSpec
from evla_sim.policies.evla.configuration_evla import (
    DARK_EVENTS_KEY,
    DARK_IMAGE_KEY,
    EvlaConfig,
)
from evla_sim.train.cache_rows import frame_tasks, write_action_rows, write_dataset_rows
from evla_sim.train.cache_workers import cache_workers, write_episodes_in_pool
from evla_sim.train.dark_frames import DarkEvents, DarkFrames, dark_frame_settings, dark_frame_source

CACHE_FORMAT = 3
"""Bumped when the cache layout or its contents change (old caches are then rebuilt).
3: the adapter's dark frames (``DARK_IMAGE_KEY``)."""


def _file_identity(root: Path) -> list[list]:
    """[relative path, size in bytes, mtime in ns] of every file under ``root`` (sorted)."""
    out = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        st = path.stat()
        out.append([str(path.relative_to(root)), st.st_size, st.st_mtime_ns])
    return out


def input_settings(config: EvlaConfig) -> dict:
    """The config fields that change what the cache holds."""
    out = {
        "fusion": config.fusion,
        "image_height": config.image_height,
        "image_width": config.image_width,
        "event_frame": config.event_frame,
        "enhance": config.enhance,
        "enhance_gamma": config.enhance_gamma,
        "clahe_clip_limit": config.clahe_clip_limit,
        "clahe_tile": config.clahe_tile,
        "retinex_sigmas": config.retinex_sigmas,
        "chunk_size": config.chunk_size,
        "dark_frames": dark_frame_settings(config),
    }
    if config.tasks:  # only then, so the caches of unconditioned policies keep their keys
        out["tasks"] = list(config.tasks)
    return out


def read_recording(root: Path) -> dict:
    """The dataset's ``recording.json``, after checking that the dataset has the features training
    reads and is whole (:func:`~evla_sim.data.integrity.dataset_problems`); DatasetError naming
    the folder, the missing features, or each problem with its file."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"dataset folder {str(root)!r} does not exist")
    meta = metadata_path(root)
    if not meta.is_file() or not (root / "meta" / "info.json").is_file():
        raise DatasetError(
            f"{str(root)!r} holds no evla-record dataset (no meta/info.json or {meta.relative_to(root)})"
            + edited_dataset_hint(root)
        )
    recording = json.loads(meta.read_text())
    problem = format_problem(root, recording)
    if problem:
        raise DatasetError(problem)
    info = json.loads((root / "meta" / "info.json").read_text())
    missing = [k for k in (IMAGE_KEY, EVENTS_INDEX_KEY, STATE_KEY, ACTION_KEY) if k not in info.get("features", {})]
    if missing:
        raise DatasetError(f"dataset {str(root)!r} lacks the features {missing}")
    problems = dataset_problems(root)
    if problems:
        raise DatasetError(f"dataset {str(root)!r} is damaged: " + "; ".join(problems))
    return recording


def open_dataset(root: Path, recording: dict):
    """The LeRobotDataset at ``root`` (local files only), a dataset that :func:`read_recording`
    has checked and whose ``recording.json`` it returned as ``recording``."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(recording.get("repo_id", "evla-sim/local"), root=root, video_backend=video_backend())


@dataclass
class TrainingCache:
    """An opened cache: memory-mapped arrays (read-only) and its manifest; ``dark``: the dark
    frames (N, 3, H, W) uint8, or None where the config uses none; ``dark_events``: the dark
    event frames, the same, or None; ``task``: (N,) each frame's index in the manifest's
    ``tasks``, or None for an unconditioned policy."""

    path: Path
    manifest: dict
    images: dict[str, np.ndarray]
    state: np.ndarray
    action: np.ndarray
    action_is_pad: np.ndarray
    episode_index: np.ndarray
    dark: np.ndarray | None = None
    dark_events: np.ndarray | None = None
    task: np.ndarray | None = None
    _episode_starts: np.ndarray | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return int(self.state.shape[0])

    @property
    def stats(self) -> dict[str, dict[str, torch.Tensor]]:
        """LeRobot's ``{key: {"mean", "std"}}`` of state and action, from the dataset."""
        return {
            k: {s: torch.tensor(v, dtype=torch.float32) for s, v in d.items()}
            for k, d in self.manifest["stats"].items()
        }

    def earlier_indices(self, indices: np.ndarray, steps: int) -> np.ndarray:
        """The frames ``steps`` control steps before ``indices``, each clamped at its episode's
        first frame (LeRobot's padding of ``delta_timestamps`` before an episode's start)."""
        if self._episode_starts is None:
            episodes = np.asarray(self.episode_index)
            first = np.r_[True, episodes[1:] != episodes[:-1]]
            self._episode_starts = np.maximum.accumulate(np.where(first, np.arange(len(episodes)), 0))
        idx = np.asarray(indices)
        return np.maximum(idx - steps, self._episode_starts[idx])

    def batch(self, indices: np.ndarray, motion_steps: int = 0) -> dict[str, torch.Tensor]:
        """The model batch (before normalisation) of the frames ``indices``: images (B, 3, H, W)
        float32 in [0, 1] (the dark frames too, under ``DARK_IMAGE_KEY`` and ``DARK_EVENTS_KEY``,
        where the cache has them), state (B, 6), action (B, chunk, 6), action_is_pad (B, chunk),
        and ``task``, a list of B instructions, where the cache has them.
        ``motion_steps`` k > 0 (``EvlaConfig.motion_steps``): the state is the pair (B, 2, 6)
        of the frames k steps earlier (:meth:`earlier_indices`) and now."""
        idx = np.sort(np.asarray(indices))  # memory-map reads in order; the order is restored below
        order = np.argsort(np.argsort(np.asarray(indices), kind="stable"), kind="stable")
        frames = dict(self.images)
        for key, array in ((DARK_IMAGE_KEY, self.dark), (DARK_EVENTS_KEY, self.dark_events)):
            if array is not None:
                frames[key] = array
        out = {k: torch.from_numpy(np.ascontiguousarray(a[idx][order])).float().div_(255.0) for k, a in frames.items()}
        out[STATE_KEY] = torch.from_numpy(np.ascontiguousarray(self.state[idx][order]))
        if motion_steps:
            earlier = torch.from_numpy(np.ascontiguousarray(self.state[self.earlier_indices(indices, motion_steps)]))
            out[STATE_KEY] = torch.stack([earlier, out[STATE_KEY]], dim=1)
        out[ACTION_KEY] = torch.from_numpy(np.ascontiguousarray(self.action[idx][order]))
        out["action_is_pad"] = torch.from_numpy(np.ascontiguousarray(self.action_is_pad[idx][order]))
        if self.task is not None:
            tasks = self.manifest["tasks"]
            out["task"] = [tasks[i] for i in self.task[idx][order]]
        return out


def open_cache(path: Path) -> TrainingCache:
    """Memory-map the arrays of a built cache folder."""
    path = Path(path)
    manifest = json.loads((path / "manifest.json").read_text())

    def load(name):
        return np.load(path / f"{name}.npy", mmap_mode="r", allow_pickle=False)

    return TrainingCache(
        path=path,
        manifest=manifest,
        images={k: load(k) for k in manifest["image_keys"]},
        state=load("state"),
        action=load("action"),
        action_is_pad=load("action_is_pad"),
        episode_index=load("episode_index"),
        dark=load(DARK_IMAGE_KEY) if manifest.get("dark_frames") else None,
        dark_events=load(DARK_EVENTS_KEY) if (manifest.get("dark_frames") or {}).get("events") else None,
        task=load("task") if manifest.get("tasks") else None,
    )


def dataset_roots(datasets: str | Path | list[str | Path] | tuple[str | Path, ...]) -> list[Path]:
    """The dataset folders of ``datasets`` (one path or several) as a list; DatasetError when it
    is empty or names a folder twice."""
    roots = [Path(datasets)] if isinstance(datasets, (str, Path)) else [Path(d) for d in datasets]
    if not roots:
        raise DatasetError("no dataset given")
    seen: dict[Path, Path] = {}
    for root in roots:
        if root.resolve() in seen:
            raise DatasetError(f"dataset {str(root)!r} is given twice (as {str(seen[root.resolve()])!r})")
        seen[root.resolve()] = root
    return roots


def cache_key(datasets: str | Path | list, config: EvlaConfig) -> tuple[str, dict]:
    """(sha256 hex, what it covers) for one or more datasets and a config."""
    covered = {
        "format": CACHE_FORMAT,
        "dataset_files": [_file_identity(root) for root in dataset_roots(datasets)],
        "inputs": input_settings(config),
    }
    digest = hashlib.sha256(json.dumps(covered, sort_keys=True).encode()).hexdigest()
    return digest, covered


def pooled_stats(parts: list[tuple[int, dict[str, np.ndarray]]]) -> dict[str, list[float]]:
    """Mean and standard deviation of the union of several frame sets, from each set's frame
    count, mean and standard deviation: mean = sum n_i m_i / N and
    var = sum n_i (s_i^2 + (m_i - mean)^2) / N (population variance, as LeRobot's stats)."""
    n = np.array([count for count, _ in parts], np.float64)
    means = np.stack([np.asarray(st["mean"], np.float64).reshape(-1) for _, st in parts])
    stds = np.stack([np.asarray(st["std"], np.float64).reshape(-1) for _, st in parts])
    mean = (n[:, None] * means).sum(0) / n.sum()
    var = (n[:, None] * (stds**2 + (means - mean) ** 2)).sum(0) / n.sum()
    return {"mean": mean.astype(np.float32).tolist(), "std": np.sqrt(var).astype(np.float32).tolist()}


def build_cache(
    datasets: str | Path | list[str | Path],
    config: EvlaConfig,
    cache_root: str | Path,
    progress: bool = True,
    recordings: list[dict] | None = None,
    workers: int | None = None,
) -> TrainingCache:
    """The cache of ``datasets`` (one dataset folder or a list, concatenated in order) for
    ``config`` under ``cache_root``: reused if one with the same hash is there, else built
    (decoded once; see the module docstring). ``recordings``: what :func:`read_recording`
    returned for each dataset, when the caller has already checked them (they are then not
    checked again); None: checked here. ``workers``: processes that build the episodes
    (:mod:`evla_sim.train.cache_workers`; the arrays are the same bit for bit for any number);
    None: :func:`~evla_sim.train.cache_workers.cache_workers`'s choice, one per core for a large cache.

    Raises:
        DatasetError: a dataset folder or one of its needed features is missing, a dataset is
            damaged (:func:`read_recording`), or a folder is given twice.
    """
    roots, cache_root = dataset_roots(datasets), Path(cache_root)
    if recordings is None:
        recordings = [read_recording(root) for root in roots]
    if len(recordings) != len(roots):
        raise ValueError(f"recordings: {len(recordings)} for {len(roots)} datasets")
    digest, covered = cache_key(roots, config)
    final = cache_root / digest[:16]
    if (final / "manifest.json").is_file() and json.loads((final / "manifest.json").read_text()).get("hash") == digest:
        return open_cache(final)

    t0 = time.perf_counter()
    opened = [(open_dataset(root, recording), recording) for root, recording in zip(roots, recordings)]
    spec = config.event_frame_spec
    columns = [EVENTS_INDEX_KEY, STATE_KEY, ACTION_KEY, "episode_index", "frame_index"]
    tables = [
        ds.hf_dataset.select_columns(columns + (["task_index"] if config.tasks else [])).with_format("numpy")[:]
        for ds, _ in opened
    ]
    task_all = (
        np.concatenate(
            [frame_tasks(root, ds, table, config.tasks) for root, (ds, _), table in zip(roots, opened, tables)]
        )
        if config.tasks
        else None
    )
    counts = [len(t["episode_index"]) for t in tables]
    n_total = sum(counts)
    keys = list(config.image_keys)
    h, w, chunk = config.image_height, config.image_width, config.chunk_size

    cache_root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest[:16]}.", dir=cache_root))
    try:
        images = {
            k: np.lib.format.open_memmap(tmp / f"{k}.npy", mode="w+", dtype=np.uint8, shape=(n_total, 3, h, w))
            for k in keys
        }
        dark_all, dark_events_all, dark_settings = None, None, dark_frame_settings(config)
        if dark_settings is not None:
            dark_all = np.lib.format.open_memmap(
                tmp / f"{DARK_IMAGE_KEY}.npy", mode="w+", dtype=np.uint8, shape=(n_total, 3, h, w)
            )
        if dark_settings is not None and dark_settings.get("events"):
            dark_events_all = np.lib.format.open_memmap(
                tmp / f"{DARK_EVENTS_KEY}.npy", mode="w+", dtype=np.uint8, shape=(n_total, 3, h, w)
            )
        state_all = np.empty((n_total, 6), np.float32)
        action_all = np.empty((n_total, chunk, 6), np.float32)
        pad_all = np.empty((n_total, chunk), bool)
        episode_all = np.empty(n_total, np.int64)
        bar = tqdm(total=n_total, desc="evla-train cache", unit="frame", disable=not progress, dynamic_ncols=True)
        n_workers = cache_workers(workers, n_total)
        darks, dark_events_by_dataset, jobs, row0 = [], [], [], 0
        for position, (root, (ds, recording), table) in enumerate(zip(roots, opened, tables)):
            source = None if dark_all is None else dark_frame_source(root, recording)
            darks.append(None if source is None else DarkFrames(dark_all, config, *source, position))
            dark_events_by_dataset.append(
                None if dark_events_all is None else DarkEvents(dark_events_all, config, source[0], position)
            )
            if n_workers == 1:
                write_dataset_rows(
                    ds, recording, table, EventStore(root), config, images, action_all, pad_all, row0, bar,
                    darks[-1], dark_events_by_dataset[-1],
                )  # fmt: skip
            else:
                write_action_rows(table, config, action_all, pad_all, row0)
                jobs += [(root, recording, position, int(e), row0) for e in np.unique(table["episode_index"])]
            row0 += len(table["episode_index"])
        if jobs:
            for a in [*images.values(), *(d for d in (dark_all, dark_events_all) if d is not None)]:
                a.flush()  # the headers, before the workers map the files
            write_episodes_in_pool(tmp, config, keys, jobs, n_workers, bar, darks, dark_events_by_dataset)
        row0, episode0, per_dataset = 0, 0, []
        for position, (root, table) in enumerate(zip(roots, tables)):
            dark, dark_events = darks[position], dark_events_by_dataset[position]
            n = len(table["episode_index"])
            state_all[row0 : row0 + n] = np.asarray(table[STATE_KEY], np.float32)
            episode_all[row0 : row0 + n] = np.asarray(table["episode_index"], np.int64) + episode0
            episodes = len(np.unique(table["episode_index"]))
            entry = {"dataset": str(root.resolve()), "frames": n, "episodes": episodes}
            if dark is not None:
                entry["dark_frames"] = dark.describe()
            if dark_events is not None:
                entry["dark_events"] = dark_events.describe()
            per_dataset.append(entry)
            row0, episode0 = row0 + n, episode0 + int(np.max(table["episode_index"], initial=-1)) + 1
        bar.close()
        for a in [*images.values(), *(d for d in (dark_all, dark_events_all) if d is not None)]:
            a.flush()
        del images, dark_all, dark_events_all
        np.save(tmp / "state.npy", state_all)
        np.save(tmp / "action.npy", action_all)
        np.save(tmp / "action_is_pad.npy", pad_all)
        np.save(tmp / "episode_index.npy", episode_all)
        if task_all is not None:
            np.save(tmp / "task.npy", task_all)
        stats = {
            k: pooled_stats([(n, ds.meta.stats[k]) for n, (ds, _) in zip(counts, opened)])
            for k in (STATE_KEY, ACTION_KEY)
        }
        manifest = {
            "hash": digest,
            "covers": covered,
            "dataset": per_dataset[0]["dataset"] if len(roots) == 1 else None,
            "datasets": per_dataset,
            "image_keys": keys,
            "frames": n_total,
            "episodes": sum(d["episodes"] for d in per_dataset),
            "event_frame_spec": None if spec is None else EventFrameSpec.to_dict(spec),
            "dark_frames": None if dark_settings is None else {"key": DARK_IMAGE_KEY, **dark_settings},
            "tasks": list(config.tasks),
            "stats": stats,
            "build_seconds": round(time.perf_counter() - t0, 3),
        }
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=1))
        if final.exists():  # a stale or partial folder of the same key
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return open_cache(final)
