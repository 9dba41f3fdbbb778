"""The DAVIS346 as a LeRobot camera (``lerobot.cameras.Camera``), camera type ``"davis346"``.

A robot configured with it (``SO100FollowerConfig(cameras={"wrist": Davis346CameraConfig()})``)
reads it through ``read_latest`` at every ``get_observation``, like any LeRobot camera. What the
image is, is set by ``output``:

* ``"aps"``: the newest APS frame, (260, 346, 3) uint8 RGB;
* ``"event_frame"``: the event frame of an :class:`~evla_sim.events.EventFrameSpec` (window,
  representation, demosaic) at the read's time, built by the same
  :class:`~evla_sim.events.EventFrameBuilder` as in the sim, (260, 346, 3) uint8.

The raw events since the previous call come from :meth:`Davis346Camera.read_events`
(:data:`~evla_sim.events.EVENT_DTYPE`, ``t`` in microseconds since ``connect``). ``replay`` names
an AEDAT4 file to use in place of the live camera (played at wall-clock speed).

LeRobot finds cameras of installed distributions named ``lerobot_camera_*``; evla-sim is not one,
so import this module before LeRobot parses its command line, e.g.
``python -c "import evla_sim.real.lerobot_camera; from lerobot.scripts.lerobot_record import main; main()" ...``
(LeRobot docs, "Bring your own hardware").
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from lerobot.cameras import Camera, CameraConfig

from evla_sim.events.spec import EventFrameBuilder, EventFrameSpec
from evla_sim.events.types import empty_events
from evla_sim.real.camera import DAVIS346_RESOLUTION, Aedat4Replay, Davis346Live, describe_devices

OUTPUTS = ("aps", "event_frame")


@CameraConfig.register_subclass("davis346")
@dataclass(kw_only=True)
class Davis346CameraConfig(CameraConfig):
    """Config of :class:`Davis346Camera` (LeRobot camera type ``"davis346"``).

    Args:
        output: ``"aps"`` or ``"event_frame"`` (see the module docstring).
        serial: the live camera's serial number (None: the only DAVIS346 found).
        replay: an ``.aedat4`` file in place of the live camera.
        exposure_s: APS exposure of the live camera (s).
        event_window, event_window_size, representation, demosaic: the event frame's
            :class:`~evla_sim.events.EventFrameSpec` fields (the paper's defaults).
    """

    fps: int | None = 30
    width: int | None = DAVIS346_RESOLUTION[0]
    height: int | None = DAVIS346_RESOLUTION[1]
    output: str = "aps"
    serial: str | None = None
    replay: str | None = None
    exposure_s: float = 0.010
    event_window: str = "recent_count"
    event_window_size: int = 2000
    representation: str = "count"
    demosaic: bool | None = None

    def __post_init__(self):
        if self.output not in OUTPUTS:
            raise ValueError(f"davis346 camera output must be one of {OUTPUTS}; got {self.output!r}")
        if (self.width, self.height) != DAVIS346_RESOLUTION:
            raise ValueError(
                f"the DAVIS346 has {DAVIS346_RESOLUTION[0]}x{DAVIS346_RESOLUTION[1]} pixels; got {self.width}x{self.height}"
            )
        if not 0 < float(self.exposure_s) <= 1.0:
            raise ValueError(f"exposure_s must be in (0, 1] seconds; got {self.exposure_s!r}")
        self.spec()  # validates the event-frame fields

    def spec(self) -> EventFrameSpec:
        return EventFrameSpec(
            window=self.event_window,
            window_size=self.event_window_size,
            representation=self.representation,
            demosaic=self.demosaic,
        )


class Davis346Camera(Camera):
    """The DAVIS346 (live through dv-processing, or an AEDAT4 replay) as a LeRobot camera."""

    def __init__(self, config: Davis346CameraConfig):
        super().__init__(config)
        self.config = config
        self._source = None
        self._image: np.ndarray | None = None
        self._image_wall = 0.0
        self._new_frame = False
        self._events: list[np.ndarray] = []
        self.image_t_us: int | None = None
        """Stream time (microseconds since connect) of the newest image: an event frame's
        time, or the end of an APS frame's exposure."""

    def __str__(self) -> str:
        return f"Davis346Camera({self.config.replay or self.config.serial or 'live'})"

    @property
    def is_connected(self) -> bool:
        return self._source is not None

    @staticmethod
    def find_cameras() -> list[dict[str, Any]]:
        """The iniVation cameras dv-processing discovers (type, model, serial)."""
        from evla_sim.real.aedat4 import import_dv

        return [
            {"type": "davis346", "id": str(d.serialNumber), "model": str(d.cameraModel)}
            for d in import_dv().io.camera.discover()
        ]

    def connect(self, warmup: bool = True) -> None:
        if self._source is not None:
            from lerobot.utils.errors import DeviceAlreadyConnectedError

            raise DeviceAlreadyConnectedError(f"{self} is already connected")
        c = self.config
        source = Aedat4Replay(c.replay) if c.replay else Davis346Live(serial=c.serial, exposure_s=c.exposure_s)
        source.start()
        source.restart_clock()
        self._builder = EventFrameBuilder(c.spec(), source.info.height, source.info.width, source.info.bayer)
        self._source, self._wall0 = source, time.perf_counter()
        self._pull()
        if warmup and self._image is None:
            self.async_read(timeout_ms=1000)

    def _now_us(self) -> int:
        return round((time.perf_counter() - self._wall0) * 1e6)

    def _pull(self) -> None:
        """Take in the stream up to now."""
        self._check_connected()
        t_us = self._now_us()
        reading = self._source.read_until(t_us)
        if reading.events.size:
            self._events.append(reading.events)
            self._builder.append(reading.events)
        if self.config.output == "event_frame":
            self._image, self._new_frame, self.image_t_us = self._builder.frame(t_us), True, t_us
            self._image_wall = time.perf_counter()
        elif reading.frames:
            self._image, self._new_frame = reading.frames[-1].rgb(), True
            self.image_t_us = reading.frames[-1].t_us
            self._image_wall = time.perf_counter()

    def _check_connected(self) -> None:
        if self._source is None:
            from lerobot.utils.errors import DeviceNotConnectedError

            raise DeviceNotConnectedError(f"{self} is not connected")

    def read(self) -> np.ndarray:
        return self.async_read()

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        """The next new image (an APS frame or event frame not returned before), waiting up to
        ``timeout_ms`` (TimeoutError naming the camera after that)."""
        deadline = time.perf_counter() + timeout_ms / 1e3
        while True:
            self._pull()
            if self._new_frame and self._image is not None:
                self._new_frame = False
                return self._image.copy()
            if time.perf_counter() > deadline:
                raise TimeoutError(f"{self}: no new frame within {timeout_ms:g} ms")
            time.sleep(0.002)

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        """The newest image now (non-blocking apart from taking in the stream so far)."""
        self._pull()
        if self._image is None:
            raise RuntimeError(f"{self} has not delivered a frame yet")
        age_ms = (time.perf_counter() - self._image_wall) * 1e3
        if age_ms > max_age_ms:
            raise TimeoutError(f"{self}: the newest frame is {age_ms:.0f} ms old (more than {max_age_ms} ms)")
        self._new_frame = False
        return self._image.copy()

    def read_events(self) -> np.ndarray:
        """The raw events since the previous call (``EVENT_DTYPE``, microseconds since connect)."""
        self._pull()
        events = np.concatenate(self._events) if self._events else empty_events()
        self._events = []
        return events

    def disconnect(self) -> None:
        self._check_connected()
        self._source.close()
        self._source = None


__all__ = ["Davis346Camera", "Davis346CameraConfig", "describe_devices"]
