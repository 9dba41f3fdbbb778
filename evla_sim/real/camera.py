"""Event-camera sources for the real driver: a live DAVIS346 through dv-processing, or an AEDAT4
recording replayed in its place (at recorded speed, or as fast as the driver asks).

Every source answers :meth:`EventCameraSource.read_until`: the events with
``t_prev < t <= t_us`` and the APS frames whose exposure ended by ``t_us``, with times in integer
microseconds since the last :meth:`~EventCameraSource.restart_clock` (the env's reset), the
same time base as the sim's events. When the stream stops (camera unplugged, replay at its end)
``read_until`` raises :class:`CameraStreamError`, and the driver releases the arm.

DAVIS346 facts (iniVation's datasheet): 346 x 260 pixels, DVS events and APS frames from the
same pixels; the colour model has an RGGB filter, whose frames dv-processing delivers
demosaicked. Exposure is set in microseconds (``setExposureDuration``).
"""

from __future__ import annotations

import datetime
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evla_sim.events.types import empty_events
from evla_sim.real.aedat4 import CameraFrame, from_dv_events, from_dv_frame, import_dv, read_aedat4

DAVIS346_RESOLUTION = (346, 260)
"""(width, height) of the DAVIS346 (pixels)."""


class CameraStreamError(RuntimeError):
    """The camera's stream stopped: no data within the timeout, a device gone, a replay ended."""


class CameraNotFoundError(RuntimeError):
    """No (matching) camera: the message lists what discovery found."""


@dataclass(frozen=True)
class CameraInfo:
    """What the driver and the policy need of the camera (the real counterpart of the sim's
    ``sensor_config``): size in pixels, whether it has the RGGB colour filter, APS exposure (s)."""

    width: int
    height: int
    bayer: bool
    exposure_s: float
    source: str

    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "bayer": self.bayer,
            "exposure_s": self.exposure_s,
            "source": self.source,
        }


@dataclass(frozen=True)
class CameraReading:
    """One control step's share of the stream: events (``EVENT_DTYPE``, microseconds since the
    clock's restart) and the APS frames completed in it (times likewise)."""

    events: np.ndarray
    frames: tuple[CameraFrame, ...]


class EventCameraSource:
    """Base of the sources; see the module docstring. A context manager (closes on exit)."""

    info: CameraInfo
    latest_frame: CameraFrame | None = None
    """The newest APS frame the source has seen (times in its own clock), also across a
    :meth:`restart_clock`; the env's reset shows it when no frame ends exactly at time 0."""

    def start(self) -> None:
        """Open the device or the file (idempotent)."""

    def restart_clock(self) -> None:
        """Make 'now' time 0 and drop what came before (called at every env reset)."""
        raise NotImplementedError

    def read_until(self, t_us: int) -> CameraReading:
        """Everything of the stream up to ``t_us`` (microseconds since the clock's restart) not
        yet returned; blocks until the stream has reached ``t_us``. Raises CameraStreamError."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the device or the file (idempotent)."""

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _relative(events: np.ndarray, t0: int) -> np.ndarray:
    out = events.copy()
    out["t"] -= t0
    return out


def _relative_frame(frame: CameraFrame, t0: int) -> CameraFrame:
    return CameraFrame(frame.image, frame.t_us - t0, frame.exposure_us)


class Aedat4Replay(EventCameraSource):
    """An AEDAT4 recording in place of the live camera.

    Args:
        path: the ``.aedat4`` file (a DAVIS recording by DV, or one exported by evla-sim).
        realtime: True waits for the recording's own time (recorded speed, as the live camera
            would deliver it); False returns at once (as fast as the driver asks).
        bayer: whether the camera had the colour filter; None: what the file records
            (evla-sim writes it), else colour exactly when the frames are 3-channel.

    The clock's first restart puts time 0 at the recording's start (its first event or frame
    end); a later restart (the next episode) continues the recording from where it is. The
    replay ends (CameraStreamError) when the driver asks past the recording's last timestamp.
    """

    def __init__(self, path: str | Path, realtime: bool = False, bayer: bool | None = None):
        self.path = Path(path)
        self.realtime = bool(realtime)
        self._bayer = bayer
        self._recording = None
        self.info = None  # set by start()

    def start(self) -> None:
        if self._recording is not None:
            return
        rec = read_aedat4(self.path)
        if not rec.frames:
            raise ValueError(f"AEDAT4 replay {self.path} has no APS frames; the driver needs the frame stream")
        if self._bayer is not None:
            bayer = bool(self._bayer)
        else:
            bayer = rec.bayer if rec.bayer is not None else rec.frames[0].image.ndim == 3
        self._recording = rec
        self.info = CameraInfo(rec.width, rec.height, bayer, rec.frames[0].exposure_us / 1e6, f"aedat4:{self.path}")
        starts = [rec.frames[0].t_us] + ([int(rec.events["t"][0])] if rec.events.size else [])
        self._cursor_us = min(starts)  # absolute time up to which the stream was returned
        self._event_i = int(np.searchsorted(rec.events["t"], self._cursor_us, side="right"))
        self._frame_i = 0
        self._end_us = max([rec.frames[-1].t_us] + ([int(rec.events["t"][-1])] if rec.events.size else []))
        self._t0 = self._cursor_us
        self._wall0 = time.perf_counter()

    def restart_clock(self) -> None:
        self.start()
        self._t0 = self._cursor_us
        self._wall0 = time.perf_counter()
        if self.latest_frame is not None:
            self.latest_frame = _relative_frame(self._recording.frames[self._frame_i - 1], self._t0)

    def read_until(self, t_us: int) -> CameraReading:
        if self._recording is None:
            raise RuntimeError("start() the replay first")
        target = self._t0 + int(t_us)
        if target > self._end_us:
            raise CameraStreamError(
                f"the AEDAT4 replay {self.path} ended at {self._end_us - self._t0} us; the driver asked for {t_us} us"
            )
        if self.realtime:
            wait = t_us / 1e6 - (time.perf_counter() - self._wall0)
            if wait > 0:
                time.sleep(wait)
        rec = self._recording
        stop = int(np.searchsorted(rec.events["t"], target, side="right"))
        events = _relative(rec.events[self._event_i : stop], self._t0)
        self._event_i = stop
        frames = []
        while self._frame_i < len(rec.frames) and rec.frames[self._frame_i].t_us <= target:
            frames.append(_relative_frame(rec.frames[self._frame_i], self._t0))
            self._frame_i += 1
        self._cursor_us = max(self._cursor_us, target)
        if frames:
            self.latest_frame = frames[-1]
        return CameraReading(events, tuple(frames))

    def close(self) -> None:
        self._recording = None


def describe_devices(devices) -> str:
    """One line per discovered camera (model, serial), or 'no camera'."""
    if not devices:
        return "discovery found no iniVation camera (is it plugged in, and may this user open USB devices?)"
    return "discovery found: " + "; ".join(
        f"{getattr(d, 'cameraModel', '?')} serial {getattr(d, 'serialNumber', '?')}" for d in devices
    )


def load_biases(path: str | Path) -> dict:
    """A DAVIS346 bias file: JSON ``{"coarse_fine": {NAME: [coarse, fine], ...}, "voltage":
    {NAME: value, ...}}`` with dv-processing's bias names (``DAVIS.Davis346BiasCF``: ``On``,
    ``Off``, ``Diff``, ``Refractory``, ``Photoreceptor``, ...; ``DAVIS.Davis346BiasVDAC``:
    ``ApsOverflowLevel``, ...). Coarse 0-7, fine 0-255, voltage in 52.4 mV steps 0-63.
    ValueError naming the file and the bad entry."""
    import json

    path = Path(path)
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read the DAVIS346 bias file {str(path)!r}: {err}") from None
    if not isinstance(raw, dict) or set(raw) - {"coarse_fine", "voltage"}:
        raise ValueError(f"bias file {path}: expected an object with 'coarse_fine' and/or 'voltage'; got {raw!r}")
    cf, volt = raw.get("coarse_fine", {}), raw.get("voltage", {})
    for name, value in cf.items():
        ok = isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)
        if not ok or not (0 <= value[0] <= 7 and 0 <= value[1] <= 255):
            raise ValueError(f"bias file {path}: coarse_fine[{name!r}] must be [coarse 0-7, fine 0-255]; got {value!r}")
    for name, value in volt.items():
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 63:
            raise ValueError(f"bias file {path}: voltage[{name!r}] must be an integer 0-63; got {value!r}")
    dv = import_dv()  # the names are dv-processing's: checked here, before any device opens
    for key, enum in _bias_enums(dv):
        known = sorted(n for n in dir(enum) if not n.startswith("_") and n not in ("name", "value"))
        for name in raw.get(key, {}):
            if name not in known:
                raise ValueError(f"bias file {path}: unknown {key} bias {name!r}; known: {', '.join(known)}")
    return {"coarse_fine": dict(cf), "voltage": dict(volt)}


def _bias_enums(dv) -> tuple:
    return (("coarse_fine", dv.io.camera.DAVIS.Davis346BiasCF), ("voltage", dv.io.camera.DAVIS.Davis346BiasVDAC))


def _apply_biases(dv, camera, biases: dict) -> None:
    setters = {"coarse_fine": camera.setDavis346BiasCoarseFine, "voltage": camera.setDavis346BiasVoltage}
    for key, enum in _bias_enums(dv):
        for name, value in biases[key].items():
            setters[key](getattr(enum, name), *(value if key == "coarse_fine" else [value]))


class Davis346Live(EventCameraSource):
    """A live DAVIS346 through dv-processing (``dv.io.camera.discover()`` then ``open()``).

    Args:
        serial: the camera's serial number (None: the only DAVIS346 found).
        exposure_s: APS exposure (s); the paper's 10 ms by default.
        timeout_s: a stream with no data for this long is taken as dropped.
        bias_file: a JSON bias file (:func:`load_biases`) applied after opening; None keeps the
            camera's default biases.
    """

    def __init__(
        self,
        serial: str | None = None,
        exposure_s: float = 0.010,
        timeout_s: float = 1.0,
        bias_file: str | Path | None = None,
    ):
        if not 0 < float(exposure_s) <= 1.0:
            raise ValueError(f"exposure_s must be in (0, 1] seconds; got {exposure_s!r}")
        self.serial, self.exposure_s, self.timeout_s = serial, float(exposure_s), float(timeout_s)
        self.bias_file = bias_file
        self.biases = None if bias_file is None else load_biases(bias_file)  # checked before any device opens
        self._camera = None
        self.info = CameraInfo(*DAVIS346_RESOLUTION, True, self.exposure_s, "davis346")

    def start(self) -> None:
        if self._camera is not None:
            return
        dv = import_dv()
        self._dv = dv
        devices = list(dv.io.camera.discover())  # open() without a camera crashes: look first
        davis = [d for d in devices if "DAVIS" in str(getattr(d, "cameraModel", "")).upper()]
        if self.serial is not None:
            davis = [d for d in davis if str(d.serialNumber) == str(self.serial)]
        if not davis:
            wanted = "a DAVIS346" if self.serial is None else f"the DAVIS346 with serial {self.serial!r}"
            raise CameraNotFoundError(f"no camera matches {wanted}: {describe_devices(devices)}")
        if len(davis) > 1:
            raise CameraNotFoundError(f"several DAVIS cameras; choose one by serial ({describe_devices(davis)})")
        camera = dv.io.camera.open(davis[0])
        resolution = tuple(camera.getFrameResolution() or ())
        if resolution != DAVIS346_RESOLUTION:
            raise CameraNotFoundError(
                f"camera {davis[0].serialNumber} has frames of {resolution}, not the DAVIS346's {DAVIS346_RESOLUTION}"
            )
        camera.setExposureDuration(datetime.timedelta(microseconds=round(self.exposure_s * 1e6)))
        if self.biases is not None:
            _apply_biases(dv, camera, self.biases)
        self._camera = camera
        self._pending_events: list[np.ndarray] = []
        self._pending_frames: list[CameraFrame] = []
        self._latest_us = 0
        self._newest_abs: CameraFrame | None = None

    def set_exposure(self, exposure_s: float) -> None:
        """Change the APS exposure (s) of the running camera."""
        if not 0 < float(exposure_s) <= 1.0:
            raise ValueError(f"exposure_s must be in (0, 1] seconds; got {exposure_s!r}")
        self.exposure_s = float(exposure_s)
        self.info = CameraInfo(*DAVIS346_RESOLUTION, self.info.bayer, self.exposure_s, "davis346")
        if self._camera is not None:
            self._camera.setExposureDuration(datetime.timedelta(microseconds=round(self.exposure_s * 1e6)))

    def _poll(self) -> bool:
        got = False
        batch = self._camera.getNextEventBatch()
        if batch is not None and not batch.isEmpty():
            events = from_dv_events(batch)
            self._pending_events.append(events)
            self._latest_us = max(self._latest_us, int(events["t"][-1]))
            got = True
        frame = self._camera.getNextFrame()
        if frame is not None:
            aps = from_dv_frame(frame)
            self._pending_frames.append(aps)
            self._newest_abs = aps
            self._latest_us = max(self._latest_us, aps.t_us)
            got = True
        return got

    def restart_clock(self) -> None:
        """Drop what was buffered (waiting up to ``timeout_s`` for a first APS frame) and make now 0."""
        self.start()
        deadline = time.perf_counter() + self.timeout_s
        while True:
            while self._poll():
                pass
            if self._newest_abs is not None or time.perf_counter() > deadline:
                break
            time.sleep(0.001)
        self._pending_events.clear()
        self._pending_frames.clear()
        self._t0 = max(self._latest_us, int(self._dv.now()))
        if self._newest_abs is not None:
            self.latest_frame = _relative_frame(self._newest_abs, self._t0)

    def read_until(self, t_us: int) -> CameraReading:
        """Events with timestamps in [0, ``t_us``] and frames whose exposure ends in (0, ``t_us``],
        on the clock restarted by :meth:`restart_clock`; data stamped before the restart is dropped."""
        target = self._t0 + int(t_us)
        last_data = time.perf_counter()
        while self._latest_us < target:
            if not self._camera.isRunning():
                raise CameraStreamError("the DAVIS346 stopped streaming (unplugged?)")
            if self._poll():
                last_data = time.perf_counter()
            elif time.perf_counter() - last_data > self.timeout_s:
                raise CameraStreamError(f"no data from the DAVIS346 for {self.timeout_s:g} s (unplugged?)")
            else:
                time.sleep(0.0005)
        events = np.concatenate(self._pending_events) if self._pending_events else empty_events()
        # a batch that straddles the reset (it was still in the driver's queue when the clock
        # restarted) holds events from before time 0: they belong to the previous episode
        events = events[events["t"] >= self._t0]
        now, later = events[events["t"] <= target], events[events["t"] > target]
        frames = [f for f in self._pending_frames if self._t0 < f.t_us <= target]
        self._pending_events = [later] if later.size else []
        self._pending_frames = [f for f in self._pending_frames if f.t_us > target]
        out = tuple(_relative_frame(f, self._t0) for f in frames)
        if out:
            self.latest_frame = out[-1]
        return CameraReading(_relative(now, self._t0), out)

    def close(self) -> None:
        self._camera = None  # dv closes the device when the object goes
