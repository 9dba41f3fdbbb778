"""Whether an ``evla-record`` dataset on disk is whole, checked before anything reads it.

LeRobot (``LeRobotDataset``, 0.6) treats a missing local file as a cue to download the dataset
from the Hugging Face Hub, so a dataset that lost a file fails offline with a network error
(httpx ``ConnectError``) rather than naming the file. A damaged journal or an interrupted save
would otherwise train on a dataset whose metadata and files disagree. :func:`dataset_problems`
lists what is wrong, each problem naming its file; the trainers refuse such a dataset with them.
"""

from __future__ import annotations

import json
from pathlib import Path

from evla_sim.data.commit import STATE_DIR
from evla_sim.data.event_files import episode_events_path
from evla_sim.records import ResultsFile

REQUIRED_META = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
"""LeRobot's metadata files, each written on every saved episode (LeRobot dataset format v3.0)."""


class DatasetError(ValueError):
    """A dataset that cannot be used (a missing folder, feature, file or metadata); the message
    names the value."""


MAX_LISTED = 5
"""Missing files named per problem (then a count)."""


def _listed(paths: list[str]) -> str:
    more = f" and {len(paths) - MAX_LISTED} more" if len(paths) > MAX_LISTED else ""
    return ", ".join(paths[:MAX_LISTED]) + more


def _episode_files(root: Path, info: dict) -> tuple[list[int], list[str]]:
    """The episode indices listed in ``meta/episodes/`` and the data and video files they name
    (LeRobot's path templates ``data_path`` and ``video_path`` of ``meta/info.json``)."""
    import pyarrow.parquet as pq

    video_keys = [k for k, f in info.get("features", {}).items() if f.get("dtype") == "video"]
    columns = ["episode_index", "data/chunk_index", "data/file_index"]
    columns += [f"videos/{k}/{part}" for k in video_keys for part in ("chunk_index", "file_index")]
    episodes: list[int] = []
    files: set[str] = set()
    for part in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet")):
        table = pq.read_table(part, columns=columns).to_pydict()
        episodes += table["episode_index"]
        for chunk, file in zip(table["data/chunk_index"], table["data/file_index"]):
            files.add(info["data_path"].format(chunk_index=chunk, file_index=file))
        for key in video_keys:
            for chunk, file in zip(table[f"videos/{key}/chunk_index"], table[f"videos/{key}/file_index"]):
                files.add(info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file))
    return episodes, sorted(files)


def dataset_problems(root: str | Path) -> list[str]:
    """What makes the evla-record dataset at ``root`` unusable, each naming its file (empty: it
    is whole): a missing LeRobot metadata, data, video or raw-event file, a damaged episode
    journal (``meta/evla_sim/episodes.jsonl``) or one whose saved episodes disagree with
    LeRobot's count, and an interrupted save (``evla-record --resume`` rolls it back)."""
    root = Path(root)
    missing_meta = [rel for rel in REQUIRED_META if not (root / rel).is_file()]
    if "meta/info.json" in missing_meta:
        return [f"{root / 'meta/info.json'} is missing"]
    problems = [f"{root / rel} is missing" for rel in missing_meta]
    try:
        info = json.loads((root / "meta" / "info.json").read_text())
    except json.JSONDecodeError as err:
        return [*problems, f"{root / 'meta/info.json'} is not JSON ({err})"]
    if (root / STATE_DIR / "pending" / "READY").exists():
        problems.append(
            f"an episode's save was interrupted ({root / STATE_DIR / 'pending'} is there): "
            f"`evla-record --resume --out {root} ...` rolls it back"
        )
    journal = root / STATE_DIR / "episodes.jsonl"
    try:
        saved = sum(1 for r in ResultsFile(journal).load().values() if r["status"] == "ok")
    except (ValueError, KeyError) as err:
        problems.append(f"the episode journal is damaged: {err}")
    else:
        total = info.get("total_episodes")
        if saved != total:
            problems.append(
                f"the episode journal {journal} records {saved} saved episodes, meta/info.json {total} "
                "(a truncated or replaced journal)"
            )
    episodes, files = _episode_files(root, info)
    if len(episodes) != info.get("total_episodes"):
        problems.append(
            f"{root / 'meta/episodes'} lists {len(episodes)} episodes, meta/info.json {info.get('total_episodes')}"
        )
    files += [str(episode_events_path(root, e).relative_to(root)) for e in episodes]
    gone = [f for f in files if not (root / f).is_file()]
    if gone:
        problems.append(f"{len(gone)} file(s) of the dataset are missing under {root}: {_listed(gone)}")
    return problems
