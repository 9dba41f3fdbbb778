"""Re-attaching the raw events and evla-sim's metadata to a dataset that LeRobot's tools rewrote.

``lerobot-edit-dataset`` (LeRobot 0.6: ``delete_episodes``, ``split``, ``merge``) writes a new
LeRobot dataset of the kept episodes, renumbered from 0, without the files LeRobot does not know:
the raw-event side files (``events/``, :mod:`evla_sim.data.event_files`) and ``meta/evla_sim/``
(``recording.json``, the episode journal). :func:`attach_events` finds, for every episode of the
edited dataset, the source episode it was copied from, by its exact ``observation.state`` and
``action`` columns (float32, the recorded values), and copies that episode's event file and
journal record under the new index, and the source's ``recording.json``. The per-frame
``events_index`` column, which points into the event file, travels with the frames
through LeRobot's tools, so it stays valid.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np

from evla_sim.data.commit import STATE_DIR
from evla_sim.data.event_files import episode_events_path
from evla_sim.data.features import ACTION_KEY, EVENTS_INDEX_KEY, STATE_KEY
from evla_sim.data.integrity import DatasetError, dataset_problems
from evla_sim.data.metadata import format_problem, metadata_path
from evla_sim.records import ResultsFile, write_atomic

ATTACH_COMMAND = "evla-record attach-events --dataset {edited} --source {source}"
"""The command that repairs an edited dataset (named in errors)."""


def _episode_fingerprints(root: Path) -> dict[str, list[int]]:
    """Each episode's fingerprint (SHA-256 of its frame-ordered state and action columns) -> the
    episode indices that have it."""
    import pyarrow.parquet as pq

    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    if not files:
        raise DatasetError(f"{root} has no data files (data/chunk-*/file-*.parquet)")
    table = pq.ParquetDataset(files).read(columns=["episode_index", "frame_index", STATE_KEY, ACTION_KEY])
    episode = table["episode_index"].to_numpy()
    frame = table["frame_index"].to_numpy()
    state = np.asarray(table[STATE_KEY].to_pylist(), np.float32)
    action = np.asarray(table[ACTION_KEY].to_pylist(), np.float32)
    out: dict[str, list[int]] = {}
    for e in np.unique(episode):
        rows = np.flatnonzero(episode == e)
        rows = rows[np.argsort(frame[rows])]
        digest = hashlib.sha256(state[rows].tobytes() + action[rows].tobytes()).hexdigest()
        out.setdefault(digest, []).append(int(e))
    return out


def _check_source(source: Path) -> dict:
    if not metadata_path(source).is_file():
        raise DatasetError(
            f"--source {source} holds no evla-sim dataset (no {metadata_path(source).relative_to(source)})"
        )
    problems = dataset_problems(source)
    if problems:
        raise DatasetError(f"--source {source} is damaged: " + "; ".join(problems))
    stored = json.loads(metadata_path(source).read_text())
    problem = format_problem(source, stored)
    if problem:
        raise DatasetError(f"--source {problem}")
    return stored


def attach_events(edited: str | Path, sources: list[str | Path]) -> int:
    """Give the LeRobot dataset ``edited`` (made by LeRobot's tools from the evla-sim datasets
    ``sources``) the raw events and evla-sim metadata of its episodes; returns how many episodes
    were attached. DatasetError, before anything is written, when ``edited`` already has them,
    lacks the event index, a source is not a whole evla-sim dataset, the sources were recorded
    with different settings, or an episode matches no source episode (or several)."""
    edited, sources = Path(edited), [Path(s) for s in sources]
    info_path = edited / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(f"--dataset {edited} holds no LeRobot dataset (no meta/info.json)")
    if metadata_path(edited).exists():
        raise DatasetError(f"--dataset {edited} already has evla-sim metadata ({metadata_path(edited)})")
    info = json.loads(info_path.read_text())
    if EVENTS_INDEX_KEY not in info.get("features", {}):
        raise DatasetError(
            f"--dataset {edited} lacks the feature {EVENTS_INDEX_KEY!r}, which points into the raw events "
            "(removed by remove_feature?): its events cannot be re-attached"
        )
    if not sources:
        raise DatasetError("give at least one --source: the evla-sim dataset(s) the edited one was made from")
    recordings = [_check_source(s) for s in sources]
    first = recordings[0]
    for source, recording in zip(sources[1:], recordings[1:]):
        differ = [k for k in ("settings", "sensor", "event_frame") if recording.get(k) != first.get(k)]
        if differ:
            raise DatasetError(f"--source {source} was recorded with other {', '.join(differ)} than {sources[0]}")

    wanted = _episode_fingerprints(edited)
    found: dict[str, list[tuple[int, int]]] = {}  # fingerprint -> [(source position, episode)]
    for position, source in enumerate(sources):
        for digest, episodes in _episode_fingerprints(source).items():
            found.setdefault(digest, []).extend((position, e) for e in episodes)
    mapping: dict[int, tuple[int, int]] = {}
    for digest, episodes in wanted.items():
        matches = found.get(digest, [])
        if len(matches) != 1 or len(episodes) != 1:
            names = ", ".join(str(s) for s in sources)
            what = "no episode" if not matches else f"{len(matches)} episodes"
            raise DatasetError(
                f"episode {episodes[0]} of {edited} matches {what} of {names} by its state and action: "
                "give the dataset(s) it was made from"
            )
        mapping[episodes[0]] = matches[0]

    journals = [ResultsFile(s / STATE_DIR / "episodes.jsonl").load() for s in sources]
    by_episode = [{r["episode_index"]: r for r in j.values() if r["status"] == "ok"} for j in journals]
    for new, (position, old) in sorted(mapping.items()):
        target = episode_events_path(edited, new)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(episode_events_path(sources[position], old), target)
    journal = ResultsFile(edited / STATE_DIR / "episodes.jsonl")
    journal.path.unlink(missing_ok=True)  # an attach killed before its recording.json: start over
    for new, (position, old) in sorted(mapping.items()):
        record = dict(by_episode[position][old])
        if len(sources) > 1:  # two recordings can share a slot's key
            record["key"] = f"{record['key']}|source={position}"
        record.update(
            episode_index=new,
            events_file=str(episode_events_path(edited, new).relative_to(edited)),
            attached_from={"dataset": str(sources[position]), "episode_index": old},
        )
        journal.append(record)
    recording = {**first, "attached_from": [str(s) for s in sources]}
    write_atomic(metadata_path(edited), (json.dumps(recording, indent=1) + "\n").encode())  # last: the commit
    return len(mapping)


def edited_dataset_hint(root: Path) -> str:
    """For a LeRobot dataset without evla-sim's metadata: how to re-attach it, when its features
    say it came from an evla-sim recording (else empty)."""
    info = Path(root) / "meta" / "info.json"
    try:
        features = json.loads(info.read_text()).get("features", {})
    except (OSError, json.JSONDecodeError):
        return ""
    if EVENTS_INDEX_KEY not in features:
        return ""
    return (
        "; it has evla-sim's event index, so LeRobot's edit tools probably wrote it (they copy neither the raw "
        "events nor meta/evla_sim/): " + ATTACH_COMMAND.format(edited=root, source="ORIGINAL_DATASET")
    )
