"""AEDAT4 files (iniVation's format, read and written with dv-processing) both ways: events and
APS frames of a simulated episode out, a recording of a real DAVIS346 back in.

    from evla_sim.real.aedat4 import CameraFrame, write_aedat4, read_aedat4
    write_aedat4("episode.aedat4", events, frames, width=346, height=260)
    rec = read_aedat4("episode.aedat4")      # rec.events (EVENT_DTYPE), rec.frames (CameraFrame, ...)

Conventions (dv-processing 2.0, https://dv-processing.inivation.com):

* events: evla-sim's :data:`~evla_sim.events.EVENT_DTYPE` (x, y pixels; ``t`` int64
  microseconds; ``p`` +1 ON / -1 OFF) <-> dv's ``EventStore`` (``timestamp`` int64 microseconds,
  ``polarity`` True for ON). Times are kept (up to the shift below): a simulated episode's
  start at 0 us, a real camera's on its own clock.
* frames: an :class:`CameraFrame` (an RGB (H, W, 3) or monochrome (H, W) uint8 image and the time
  its exposure *ends*, as the sim's APS frame at a control step) <-> a ``dv.Frame`` whose
  ``timestamp`` is the start of exposure and ``exposure`` its duration (libcaer's DAVIS frames
  carry both start- and end-of-exposure times; evla-sim writes and reads the start).
  Colour images are stored in OpenCV's BGR channel order (what DV and OpenCV show as colour)
  and read back as RGB.
* AEDAT4 streams cannot hold negative times, and the sim's reset frame starts its exposure
  before 0: a file may hold every time shifted by ``time_offset_us`` (stored in the streams'
  metadata as ``evla_time_offset_us``), which :func:`read_aedat4` takes off again.

dv-processing is the ``real`` extra (``pip install 'evla-sim[real]'``); it is imported only
when a file is read or written.
"""

from __future__ import annotations

import datetime
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Self

import numpy as np

from evla_sim.events.types import EVENT_DTYPE, empty_events, validate_events
from evla_sim.rollout import RolloutObserver

OFFSET_KEY = "evla_time_offset_us"
DESCRIPTION_KEY = "description"


def offset_description(time_offset_us: int) -> str:
    """The streams' description in a file whose times are shifted (DV tools show it)."""
    return (
        f"written by evla-sim: every timestamp is the episode's time + {time_offset_us} us "
        f"({OFFSET_KEY}); the episode starts at {time_offset_us} us, its first APS exposure at 0"
    )


"""Stream-metadata key of the shift of a file's times (microseconds; see the module docstring)."""

BAYER_KEY = "evla_bayer"
"""Frame-stream metadata key: "true" if the camera had the RGGB colour filter, "false" if not
(written by evla-sim when known; the frames alone cannot tell a monochrome sensor's RGB frames)."""

DEFAULT_CAMERA_NAME = "DAVIS346_evla-sim"
"""Camera name written by :func:`write_aedat4` (dv's files name the camera that recorded them)."""

EVENT_BATCH = 1 << 20
"""Events written per ``EventStore`` (bounds the memory of one conversion)."""


def import_dv():
    """dv-processing, or ImportError naming the extra that installs it."""
    try:
        import dv_processing
    except ImportError as err:
        raise ImportError("AEDAT4 files and the DAVIS346 need dv-processing: pip install 'evla-sim[real]'") from err
    return dv_processing


@dataclass(frozen=True)
class CameraFrame:
    """One APS frame as a camera or an AEDAT4 file delivers it: ``image`` (H, W, 3) RGB or
    (H, W) monochrome uint8; ``t_us`` the end of its exposure and ``exposure_us`` its duration
    (integer microseconds). The simulator's own frame, with its exposure window, is
    :class:`evla_sim.sensors.ApsFrame`."""

    image: np.ndarray
    t_us: int
    exposure_us: int

    def __post_init__(self):
        image = np.asarray(self.image)
        if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
            raise ValueError(f"an APS frame must be (H, W) or (H, W, 3) uint8; got {image.dtype} {image.shape}")
        for name in ("t_us", "exposure_us"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"CameraFrame.{name} must be an integer (microseconds); got {value!r}")
        if self.exposure_us < 0:
            raise ValueError(f"CameraFrame.exposure_us must be >= 0; got {self.exposure_us}")
        object.__setattr__(self, "image", image)
        object.__setattr__(self, "t_us", int(self.t_us))
        object.__setattr__(self, "exposure_us", int(self.exposure_us))

    def rgb(self) -> np.ndarray:
        """The image as (H, W, 3) uint8 (a monochrome frame repeated over three channels)."""
        return self.image if self.image.ndim == 3 else np.repeat(self.image[:, :, None], 3, axis=2)


@dataclass(frozen=True)
class Aedat4Recording:
    """Everything of an AEDAT4 file's event and frame streams."""

    events: np.ndarray
    frames: tuple[CameraFrame, ...]
    width: int
    height: int
    camera_name: str
    bayer: bool | None = None
    """Whether the camera had the colour filter, if the file says (:data:`BAYER_KEY`)."""


# --- conversions ----------------------------------------------------------------------------
def to_dv_events(dv, events: np.ndarray, time_offset_us: int = 0):
    """An ``EventStore`` of time-sorted :data:`EVENT_DTYPE` events (times + ``time_offset_us``)."""
    store = dv.EventStore()
    push = store.push_back
    for t, x, y, p in zip(
        (events["t"] + time_offset_us).tolist(),
        events["x"].tolist(),
        events["y"].tolist(),
        (events["p"] > 0).tolist(),
        strict=True,
    ):
        push(t, x, y, p)
    return store


def from_dv_events(store, time_offset_us: int = 0) -> np.ndarray:
    """:data:`EVENT_DTYPE` events of a dv ``EventStore`` (or None: no events), times - ``time_offset_us``."""
    if store is None or store.isEmpty():
        return empty_events()
    a = store.numpy()
    out = np.empty(a.shape[0], EVENT_DTYPE)
    out["x"], out["y"], out["t"] = a["x"], a["y"], a["timestamp"] - time_offset_us
    out["p"] = np.where(a["polarity"] > 0, 1, -1)
    return out


def to_dv_frame(dv, frame: CameraFrame, time_offset_us: int = 0):
    image = frame.image[:, :, ::-1] if frame.image.ndim == 3 else frame.image  # RGB -> BGR
    return dv.Frame(
        frame.t_us - frame.exposure_us + time_offset_us,
        frame.exposure_us,
        0,
        0,
        np.ascontiguousarray(image),
        dv.FrameSource.SENSOR,
    )


def from_dv_frame(frame, time_offset_us: int = 0) -> CameraFrame:
    image = np.asarray(frame.image)
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    elif image.ndim == 3:
        image = image[:, :, ::-1]  # BGR -> RGB
    exposure = frame.exposure
    exposure_us = round(exposure.total_seconds() * 1e6) if isinstance(exposure, datetime.timedelta) else int(exposure)
    t_us = int(frame.timestamp) + exposure_us - time_offset_us
    return CameraFrame(np.ascontiguousarray(image, dtype=np.uint8), t_us, exposure_us)


# --- writing --------------------------------------------------------------------------------
class Aedat4Writer:
    """Writes events and frames to a new AEDAT4 file as they come (a context manager).

    ``write_events`` takes time-sorted :data:`EVENT_DTYPE` arrays whose times do not go back
    from one call to the next; ``write_frame`` takes :class:`CameraFrame` s in time order. Every
    time is written plus ``time_offset_us`` (>= 0), and must then be >= 0 (a frame: the start
    of its exposure). ``bayer`` (if known) records whether the camera had the colour filter.
    """

    def __init__(
        self,
        path: str | Path,
        width: int,
        height: int,
        camera_name: str = DEFAULT_CAMERA_NAME,
        time_offset_us: int = 0,
        bayer: bool | None = None,
    ):
        if isinstance(time_offset_us, bool) or not isinstance(time_offset_us, (int, np.integer)) or time_offset_us < 0:
            raise ValueError(f"time_offset_us must be an integer >= 0 (microseconds); got {time_offset_us!r}")
        dv = import_dv()
        self.path = Path(path)
        if self.path.suffix != ".aedat4":
            raise ValueError(f"an AEDAT4 file name must end in .aedat4; got {str(self.path)!r}")
        if self.path.exists():
            raise ValueError(f"{self.path} exists; choose a new file name")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.width, self.height = int(width), int(height)
        self._dv = dv
        self.time_offset_us = int(time_offset_us)
        config = dv.io.MonoCameraWriter.DAVISConfig(camera_name, (self.width, self.height))
        for stream in ("events", "frames"):
            config.addStreamMetadata(stream, (OFFSET_KEY, str(self.time_offset_us)))
            if self.time_offset_us:  # what a DV user sees in the file's stream info
                config.addStreamMetadata(stream, (DESCRIPTION_KEY, offset_description(self.time_offset_us)))
        if bayer is not None:
            config.addStreamMetadata("frames", (BAYER_KEY, "true" if bayer else "false"))
        self._writer = dv.io.MonoCameraWriter(str(self.path), config)
        self._last_t: int | None = None
        self._last_frame_t: int | None = None
        self.events_written = self.frames_written = 0

    def write_events(self, events: np.ndarray) -> None:
        events = np.asarray(events).view(np.ndarray)
        validate_events(events, self.width, self.height)
        if not events.size:
            return
        if int(events["t"][0]) + self.time_offset_us < 0:
            raise ValueError(
                f"event time {int(events['t'][0])} us is before the file's start; "
                f"write with time_offset_us >= {-int(events['t'][0])}"
            )
        if self._last_t is not None and int(events["t"][0]) < self._last_t:
            raise ValueError(
                f"events must not go back in time between writes: t={int(events['t'][0])} us after {self._last_t} us"
            )
        for start in range(0, events.size, EVENT_BATCH):
            self._writer.writeEvents(to_dv_events(self._dv, events[start : start + EVENT_BATCH], self.time_offset_us))
        self._last_t = int(events["t"][-1])
        self.events_written += int(events.size)

    def write_frame(self, frame: CameraFrame) -> None:
        if frame.image.shape[:2] != (self.height, self.width):
            raise ValueError(
                f"frame of {frame.image.shape[1]}x{frame.image.shape[0]} pixels in a {self.width}x{self.height} file"
            )
        if self._last_frame_t is not None and frame.t_us < self._last_frame_t:
            raise ValueError(f"frames must come in time order: t={frame.t_us} us after {self._last_frame_t} us")
        start_us = frame.t_us - frame.exposure_us
        if start_us + self.time_offset_us < 0:
            raise ValueError(
                f"the frame ending at {frame.t_us} us starts its exposure at {start_us} us, before the file's "
                f"start; write with time_offset_us >= {-start_us}"
            )
        self._writer.writeFrame(to_dv_frame(self._dv, frame, self.time_offset_us))
        self._last_frame_t = frame.t_us
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (dv writes on its own thread; dropping the writer flushes it)."""
        self._writer = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_aedat4(
    path: str | Path,
    events: np.ndarray,
    frames: Iterable[CameraFrame],
    width: int,
    height: int,
    camera_name: str = DEFAULT_CAMERA_NAME,
    time_offset_us: int | None = None,
    bayer: bool | None = None,
) -> Path:
    """Write time-sorted events and time-ordered frames to a new AEDAT4 file; returns its path.
    ``time_offset_us`` None: just enough shift that no time in the file is negative (the first
    frame's start of exposure, the first event)."""
    frames = list(frames)
    if time_offset_us is None:
        starts = [f.t_us - f.exposure_us for f in frames[:1]] + ([int(events["t"][0])] if len(events) else [])
        time_offset_us = max([0] + [-t for t in starts])
    with Aedat4Writer(path, width, height, camera_name, time_offset_us, bayer) as writer:
        writer.write_events(events)
        for frame in frames:
            writer.write_frame(frame)
    return Path(path)


# --- reading --------------------------------------------------------------------------------
def open_recording(path: str | Path):
    """A dv ``MonoCameraRecording`` of ``path`` (ValueError naming the file if it is not one)."""
    dv = import_dv()
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"AEDAT4 file {str(path)!r} does not exist")
    try:
        return dv.io.MonoCameraRecording(str(path))
    except RuntimeError as err:
        raise ValueError(f"{path} is not a readable AEDAT4 recording: {dv_reason(err)}") from None


def dv_reason(err: Exception) -> str:
    """The reason in a dv-processing C++ exception's message, without the source location line
    and the native stack trace that follow it (dv-processing 1.7 appends both)."""
    lines = str(err).split("\n")
    if "Stacktrace:" in lines:
        lines = lines[: lines.index("Stacktrace:")]
    lines = [line for line in lines if line.strip() and not _SOURCE_LINE.match(line)]
    return " ".join(line.strip() for line in lines) or str(err).strip()


_SOURCE_LINE = re.compile(r"^\S+\.(?:hpp|cpp|h)\(\d+\): ")
"""The first line of a dv-processing exception: ``file.hpp(313): function signature``."""


def time_offset_of(recording, stream: str) -> int:
    """The shift evla-sim wrote into a stream's times (0 for files from elsewhere)."""
    value = recording.getStreamMetadataValue(stream, OFFSET_KEY)
    return 0 if value is None else int(value)


def iter_event_batches(recording) -> Iterator[np.ndarray]:
    """The recording's event batches, in file order (:data:`EVENT_DTYPE`)."""
    if not recording.isEventStreamAvailable():
        return
    offset = time_offset_of(recording, "events")
    while True:
        batch = recording.getNextEventBatch()
        if batch is None:
            return
        yield from_dv_events(batch, offset)


def iter_frames(recording) -> Iterator[CameraFrame]:
    """The recording's APS frames, in file order."""
    if not recording.isFrameStreamAvailable():
        return
    offset = time_offset_of(recording, "frames")
    while True:
        frame = recording.getNextFrame()
        if frame is None:
            return
        yield from_dv_frame(frame, offset)


def read_aedat4(path: str | Path) -> Aedat4Recording:
    """Every event and frame of an AEDAT4 file (each stream read to its end on its own)."""
    recording = open_recording(path)
    batches = list(iter_event_batches(recording))
    events = np.concatenate(batches) if batches else empty_events()
    frames = tuple(iter_frames(recording))
    resolution = (
        recording.getEventResolution() if recording.isEventStreamAvailable() else recording.getFrameResolution()
    )
    width, height = (int(v) for v in resolution)
    bayer = recording.getStreamMetadataValue("frames", BAYER_KEY) if recording.isFrameStreamAvailable() else None
    return Aedat4Recording(
        events, frames, width, height, recording.getCameraName(), None if bayer is None else bayer == "true"
    )


# --- from a rollout -------------------------------------------------------------------------
class Aedat4EpisodeWriter(RolloutObserver):
    """A :class:`~evla_sim.rollout.RolloutObserver` that writes one episode's events and APS
    frames (``obs["image"]``, its exposure ending at the step's ``info["t_us"]``) to an AEDAT4
    file: the sim's or the real driver's episode, as a DAVIS346 would have recorded it.

        writer = Aedat4EpisodeWriter("episode.aedat4", exposure_us=10_000, bayer=True)
        run_episode(env, policy, seed=0, observers=[writer])
    """

    def __init__(
        self, path: str | Path, exposure_us: int, bayer: bool | None = None, camera_name: str = DEFAULT_CAMERA_NAME
    ):
        self.path, self.exposure_us, self.camera_name = Path(path), int(exposure_us), camera_name
        self.bayer = bayer
        # the reset frame (t = 0) starts its exposure at -exposure_us: shift the file by that
        self._writer: Aedat4Writer | None = None

    def on_reset(self, step) -> None:
        height, width = step.obs["image"].shape[:2]
        self._writer = Aedat4Writer(self.path, width, height, self.camera_name, self.exposure_us, self.bayer)
        self._write(step)

    def on_step(self, step) -> None:
        self._write(step)

    def on_end(self, outcome) -> None:
        if self._writer is not None:
            self._writer.close()

    def _write(self, step) -> None:
        self._writer.write_events(step.obs["events"])
        self._writer.write_frame(CameraFrame(np.asarray(step.obs["image"]), int(step.info["t_us"]), self.exposure_us))
