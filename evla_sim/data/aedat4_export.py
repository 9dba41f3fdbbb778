"""Export a recorded episode (``evla-record`` dataset, sim or real) to an AEDAT4 file, as a
DAVIS346 would have recorded it: every raw event of the episode's side file, exactly, and one
APS frame per dataset frame.

    evla-record export-aedat4 --dataset data/demos --episode 3 --out ep3.aedat4

Frame ``i`` of the episode is the APS frame whose exposure ended at control step ``i``
(``t = round(i * 1e6 / 30)`` us, the events' time base) with the dataset's exposure. The APS
frames are stored in the dataset as video (AV1, lossy), so the file holds the decoded video
frames, not the sensor's original pixels; the events are the originals. The file's times are
shifted by one exposure (stream metadata ``evla_time_offset_us``; AEDAT4 cannot hold the
negative start of the first frame's exposure) and :func:`evla_sim.real.aedat4.read_aedat4`
takes the shift off again.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evla_sim.data.attach_events import edited_dataset_hint
from evla_sim.data.event_files import read_episode_events
from evla_sim.data.features import IMAGE_KEY
from evla_sim.data.integrity import dataset_problems
from evla_sim.data.metadata import RecordingError, format_problem, metadata_path
from evla_sim.data.writer import import_lerobot_dataset
from evla_sim.robot import step_time_us


@dataclass(frozen=True)
class ExportSummary:
    path: str
    episode: int
    events: int
    frames: int
    duration_s: float

    def format(self) -> str:
        return (
            f"wrote {self.path}: episode {self.episode}, {self.events} events, {self.frames} APS frames, "
            f"{self.duration_s:.2f} s"
        )


def _video_frame(item) -> np.ndarray:
    """A LeRobot item's APS frame (float CHW in [0, 1]) as (H, W, 3) uint8."""
    image = np.asarray(item[IMAGE_KEY])
    return np.clip(np.rint(np.moveaxis(image, 0, -1) * 255.0), 0, 255).astype(np.uint8)


def export_episode_aedat4(root: str | Path, episode: int, out: str | Path) -> ExportSummary:
    """Write episode ``episode`` of the evla-sim dataset at ``root`` to the new AEDAT4 file ``out``.

    Raises:
        RecordingError: ``root`` holds no evla-sim dataset, or no such episode.
        ValueError: ``out`` exists or does not end in ``.aedat4``.
    """
    from evla_sim.real.aedat4 import Aedat4Writer, CameraFrame

    root = Path(root)
    meta_file = metadata_path(root)
    if not meta_file.is_file():
        raise RecordingError(
            f"{root} holds no evla-sim dataset (no {meta_file.relative_to(root)})" + edited_dataset_hint(root)
        )
    problems = dataset_problems(root)
    if problems:
        raise RecordingError(f"{root} is damaged: " + "; ".join(problems))
    meta = json.loads(meta_file.read_text())
    problem = format_problem(root, meta)
    if problem:
        raise RecordingError(problem)
    info = json.loads((root / "meta" / "info.json").read_text())
    total = int(info["total_episodes"])
    if isinstance(episode, bool) or not isinstance(episode, int) or not 0 <= episode < total:
        raise RecordingError(f"episode must be an integer in 0 ... {total - 1} ({root} has {total}); got {episode!r}")
    settings = meta["settings"]
    exposure_us = round(float(settings["exposure_s"]) * 1e6)
    width, height = int(settings["width"]), int(settings["height"])
    events = np.asarray(read_episode_events(root, episode))
    dataset = import_lerobot_dataset()(meta["repo_id"], root=root, episodes=[episode])
    bayer = bool(settings["bayer"])
    with Aedat4Writer(out, width, height, time_offset_us=exposure_us, bayer=bayer) as writer:
        writer.write_events(events)
        frames = 0
        for i in range(len(dataset)):  # the selected episode's frames
            item = dataset[i]
            t_us = step_time_us(int(item["frame_index"]))
            writer.write_frame(CameraFrame(_video_frame(item), t_us, exposure_us))
            frames += 1
    last = max(step_time_us(frames - 1), int(events["t"][-1]) if events.size else 0)
    return ExportSummary(str(out), episode, int(events.size), frames, last / 1e6)
