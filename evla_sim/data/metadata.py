"""An evla-sim dataset's own metadata, ``meta/evla_sim/recording.json``, and the checks on a
folder before recording into it (a new dataset, or one to resume)."""

from __future__ import annotations

import json
from pathlib import Path

from evla_sim.data import event_files
from evla_sim.data.commit import STATE_DIR
from evla_sim.data.features import ACTION_KEY, EVENT_FRAME_KEY, EVENTS_INDEX_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.data.settings import RecordingSettings
from evla_sim.records import ResultsFile

FORMAT_VERSION = 3
"""The evla-sim dataset format: 3, the per-frame event index is ``events_index``, outside
``observation.*`` (format 2 named it ``observation.events_index``, which stock LeRobot policies
took as a state input); since 2, the event frame is one ``EventFrameSpec``
(``settings.event_frame``) and the sensor entry is the configuration the env used."""


class RecordingError(ValueError):
    """A recording cannot start or continue (bad output path, settings mismatch, ...)."""


def _flat(settings: dict) -> dict:
    """Settings with the event-frame spec's fields as ``event_frame.<field>`` (for messages)."""
    out = {k: v for k, v in settings.items() if k != "event_frame"}
    out.update({f"event_frame.{k}": v for k, v in (settings.get("event_frame") or {}).items()})
    return out


def metadata_path(root: Path) -> Path:
    """Where a dataset at ``root`` keeps ``recording.json``."""
    return Path(root) / STATE_DIR / "recording.json"


def saved_episodes(root: Path) -> int:
    """Episodes committed in the dataset's journal."""
    records = ResultsFile(Path(root) / STATE_DIR / "episodes.jsonl").load()
    return sum(1 for r in records.values() if r["status"] == "ok")


def check_new_root(root: Path) -> None:
    """Raise :class:`RecordingError` unless a new dataset can be created at ``root``: it does not
    exist, or is an empty folder, and its parent is writable."""
    if root.exists() and not root.is_dir():
        raise RecordingError(f"output path {root} is a file, not a folder")
    if root.is_dir() and any(root.iterdir()):
        if (root / STATE_DIR / "recording.json").exists():
            episodes = saved_episodes(root)
            raise RecordingError(
                f"{root} already holds an evla-sim dataset ({episodes} episodes); pass --resume to "
                f"append to it, or choose a new output folder"
            )
        if (root / "meta" / "info.json").exists():
            raise RecordingError(
                f"{root} holds a LeRobot dataset not recorded by evla-record; choose a new output folder"
            )
        raise RecordingError(f"output folder {root} is not empty and holds no dataset; choose a new or empty folder")
    try:
        root.parent.mkdir(parents=True, exist_ok=True)
        if root.is_dir():
            root.rmdir()  # empty: LeRobot creates the folder itself
        probe = root.parent / f".{root.name}.evla-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise RecordingError(f"cannot create the output folder {root}: {err.strerror or err}") from None


def format_problem(root: Path, stored: dict) -> str | None:
    """Why the dataset at ``root`` (its ``recording.json`` ``stored``) cannot be read by this
    evla-sim, naming its format and how to re-record it; None when it is of this format."""
    version = stored.get("format_version")
    if version == FORMAT_VERSION:
        return None
    why = (
        " (format 3 moved the per-frame event index out of observation.*, where stock LeRobot policies took it "
        "as a state input)"
        if isinstance(version, int) and version < 3
        else ""
    )
    return (
        f"{root} is evla-sim dataset format {version}; this evla-sim reads format {FORMAT_VERSION}{why}. "
        "Re-record it: `evla-bench pipeline --stage record` for the study's datasets, or `evla-record --out NEW "
        "...` with the settings in its meta/evla_sim/recording.json"
    )


def load_for_resume(root: Path, settings: RecordingSettings) -> dict:
    """The stored metadata of the dataset at ``root``, after checking that it can be resumed with
    ``settings`` (its format version and every setting the same; the error names each that
    differs)."""
    meta = metadata_path(root)
    if not meta.exists():
        what = (
            "does not exist"
            if not root.exists()
            else ("is a file" if not root.is_dir() else "holds no evla-sim dataset (no meta/evla_sim/recording.json)")
        )
        raise RecordingError(f"cannot resume: {root} {what}")
    stored = json.loads(meta.read_text())
    problem = format_problem(root, stored)
    if problem:
        raise RecordingError(f"cannot resume: {problem}")
    mine, theirs = _flat(settings.to_dict()), _flat(stored["settings"])
    differ = {k: (theirs.get(k), v) for k, v in mine.items() if theirs.get(k) != v}
    if differ:
        detail = "; ".join(f"{k}: dataset {a!r}, now {b!r}" for k, (a, b) in differ.items())
        raise RecordingError(f"cannot resume {root} with other settings ({detail})")
    return stored


def recording_metadata(settings: RecordingSettings, repo_id: str) -> dict:
    """A new dataset's ``recording.json``: format, settings, features, the event-frame spec, the
    raw-event layout and the run context; ``sensor`` and ``env_specs`` are filled as envs are made."""
    from evla_sim.provenance import run_context

    s = settings
    return {
        "format_version": FORMAT_VERSION,
        "repo_id": repo_id,
        "settings": s.to_dict(),
        "features": {
            IMAGE_KEY: "APS frame (uint8 RGB, video)",
            EVENT_FRAME_KEY: f"event frame ({s.event_frame.describe()}) at the frame's time, uint8 PNG; "
            f"its spec is 'event_frame'",
            EVENTS_INDEX_KEY: f"[start, stop) into {event_files.EVENTS_DIR}/chunk-CCC/episode_EEEEEE.npy",
            STATE_KEY: "measured joint positions, LeRobot SO100 units",
            ACTION_KEY: "joint targets, LeRobot SO100 units",
        },
        "event_frame": s.event_frame.to_dict(),
        "raw_events": {
            "path": f"{event_files.EVENTS_DIR}/chunk-{{chunk:03d}}/episode_{{episode:06d}}.npy",
            "chunk_size": event_files.CHUNK_SIZE,
            "dtype": [list(d) for d in event_files.EVENT_DTYPE.descr],
            "time_unit": "microseconds since the episode's reset",
        },
        "sensor": None,  # the configuration the first env used (see _env_for)
        "env_specs": {},
        "created_by": run_context(),
    }
