"""The live DAVIS346 source against a stand-in for dv-processing's camera API (discover, open,
getNextEventBatch, getNextFrame, setExposureDuration): discovery first, with errors that list
what was found; exposure set; events and frames cut at the step's time on the camera's clock;
a stream that stops raises CameraStreamError. dv's own EventStore and Frame carry the data."""

import datetime
import time
from types import SimpleNamespace

import dv_processing as dv
import numpy as np
import pytest

from evla_sim.real import camera as camera_module
from evla_sim.real.camera import CameraNotFoundError, CameraStreamError, Davis346Live

T0 = 5_000_000  # the camera clock at the reset (us)


class FakeDavis:
    """Hands out 1 ms event batches and a frame every 1/30 s as its clock (wall time, starting at
    T0 - 2 ms) passes them, from T0 - 2 ms to T0 + 200 ms; then it stops."""

    def __init__(self):
        self.exposure = None
        self.biases = {}
        self.t = T0 - 2_000
        self.next_frame = T0 - 1_000
        self.late = []  # batches handed out before the clock's own, as a queue the host drains late
        self._wall0 = time.perf_counter()

    def now(self) -> int:
        return T0 - 2_000 + round((time.perf_counter() - self._wall0) * 1e6)

    def getFrameResolution(self):
        return (346, 260)

    def setExposureDuration(self, value):
        self.exposure = value

    def setDavis346BiasCoarseFine(self, bias, coarse, fine):
        self.biases[bias.name] = (coarse, fine)

    def setDavis346BiasVoltage(self, bias, value):
        self.biases[bias.name] = value

    def isRunning(self):
        return self.t < T0 + 200_000

    def getNextEventBatch(self):
        if self.late:
            return self.late.pop(0)
        if not self.isRunning() or self.t + 1_000 > self.now():
            return None
        store = dv.EventStore()
        for i in range(10):
            store.push_back(self.t + i * 100, i, 2 * i, i % 2 == 0)
        self.t += 1_000
        return store

    def getNextFrame(self):
        if self.t < self.next_frame or not self.isRunning() or self.next_frame > self.now():
            return None
        image = np.full((260, 346, 3), self.next_frame % 251, np.uint8)
        frame = dv.Frame(self.next_frame - 10_000, 10_000, 0, 0, image, dv.FrameSource.SENSOR)
        self.next_frame += 33_333
        return frame


def fake_dv(devices, camera=None):
    opened = []

    def open_(descriptor):
        opened.append(descriptor)
        return camera

    io = SimpleNamespace(camera=SimpleNamespace(discover=lambda: list(devices), open=open_, DAVIS=dv.io.camera.DAVIS))
    return SimpleNamespace(io=io, now=camera.now if camera else time.time), opened


def device(model, serial):
    return SimpleNamespace(cameraModel=model, serialNumber=serial)


@pytest.mark.parametrize(
    "devices, serial, message",
    [
        ([], None, "discovery found no iniVation camera"),
        ([device("DVXplorer", "DXA0042")], None, "DVXplorer serial DXA0042"),
        ([device("DAVIS346", "00000499")], "123", "serial '123'.*DAVIS346 serial 00000499"),
    ],
)
def test_discovery_comes_first_and_names_what_it_found(monkeypatch, devices, serial, message):
    fake, opened = fake_dv(devices)
    monkeypatch.setattr(camera_module, "import_dv", lambda: fake)
    with pytest.raises(CameraNotFoundError, match=message):
        Davis346Live(serial=serial).start()
    assert opened == []  # open() is never called without a matching camera (it crashes with none)


def test_events_and_frames_are_cut_at_the_step_time(monkeypatch):
    davis = FakeDavis()
    fake, opened = fake_dv([device("DAVIS346", "00000499")], davis)
    monkeypatch.setattr(camera_module, "import_dv", lambda: fake)
    source = Davis346Live(exposure_s=0.004, timeout_s=0.2)
    source.start()
    assert davis.exposure == datetime.timedelta(microseconds=4000) and len(opened) == 1
    source.restart_clock()
    assert source.latest_frame is not None and source.latest_frame.t_us <= 0  # the frame before the reset
    t0 = source._t0
    first = source.read_until(33_333)
    t = first.events["t"]
    assert t.size and t.min() >= 0 and t.max() <= 33_333
    second = source.read_until(66_667)
    assert second.events["t"].min() > t.max() and second.events["t"].max() <= 66_667
    frame_ends = [T0 - 1_000 + k * 33_333 - t0 for k in range(1, 4)]
    assert [f.t_us for f in first.frames + second.frames] == [t for t in frame_ends if 0 < t <= 66_667]
    with pytest.raises(CameraStreamError, match="stopped streaming"):
        source.read_until(1_000_000)
    source.set_exposure(0.02)
    assert davis.exposure == datetime.timedelta(microseconds=20_000)
    with pytest.raises(ValueError, match="exposure_s"):
        source.set_exposure(0)


def test_a_batch_that_straddles_the_reset_loses_its_part_before_time_zero(monkeypatch):
    davis = FakeDavis()
    fake, _ = fake_dv([device("DAVIS346", "00000499")], davis)
    monkeypatch.setattr(camera_module, "import_dv", lambda: fake)
    source = Davis346Live(timeout_s=0.2)
    source.restart_clock()
    t0 = source._t0
    late = dv.EventStore()
    for dt in (-900, -1, 0, 400):  # still queued in the driver when the clock restarted
        late.push_back(t0 + dt, 7, 7, True)
    davis.late.append(late)
    t = source.read_until(10_000).events["t"]
    assert t.min() == 0 and 400 in t and not (t < 0).any()


def test_a_bias_file_is_checked_and_applied(monkeypatch, tmp_path):
    import json

    from evla_sim.real.camera import load_biases

    good = tmp_path / "biases.json"
    good.write_text(
        json.dumps({"coarse_fine": {"On": [5, 255], "Refractory": [4, 3]}, "voltage": {"ApsOverflowLevel": 27}})
    )
    davis = FakeDavis()
    fake, _ = fake_dv([device("DAVIS346", "1")], davis)
    monkeypatch.setattr(camera_module, "import_dv", lambda: fake)
    Davis346Live(bias_file=good).start()
    assert davis.biases == {"On": (5, 255), "Refractory": (4, 3), "ApsOverflowLevel": 27}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"coarse_fine": {"On": [9, 0]}}))
    with pytest.raises(ValueError, match=r"coarse_fine\['On'\] must be \[coarse 0-7"):
        load_biases(bad)
    bad.write_text(json.dumps({"coarse_fine": {"Onn": [1, 1]}}))
    with pytest.raises(ValueError, match="unknown coarse_fine bias 'Onn'; known: .*Diff"):
        Davis346Live(bias_file=bad).start()
    with pytest.raises(ValueError, match="cannot read the DAVIS346 bias file"):
        Davis346Live(bias_file=tmp_path / "missing.json")
