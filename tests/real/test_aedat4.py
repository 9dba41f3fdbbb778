"""AEDAT4 both ways: events and APS frames written with dv-processing's MonoCameraWriter read
back exactly (every event's x, y, t, p; every frame's pixels and times), from synthetic streams
and from a sim rollout."""

import numpy as np
import pytest

from evla_sim.events.types import empty_events
from evla_sim.real.aedat4 import Aedat4EpisodeWriter, CameraFrame, read_aedat4, write_aedat4
from tests.real.conftest import H, W, synthetic_stream


@pytest.mark.parametrize("colour", [True, False])
def test_every_event_and_frame_reads_back_exactly(tmp_path, colour):
    events, frames = synthetic_stream(np.random.default_rng(1), colour=colour)
    events[5]["t"] = events[4]["t"]  # equal timestamps survive in order
    path = write_aedat4(tmp_path / "x.aedat4", events, frames, W, H)
    rec = read_aedat4(path)
    assert (rec.width, rec.height) == (W, H)
    assert rec.events.dtype == events.dtype and rec.events.size == events.size > 50_000
    assert np.array_equal(rec.events, events)
    assert len(rec.frames) == len(frames)
    for got, want in zip(rec.frames, frames, strict=True):
        assert (got.t_us, got.exposure_us) == (want.t_us, want.exposure_us)
        assert got.image.shape == want.image.shape and np.array_equal(got.image, want.image)


def test_colour_frames_are_stored_bgr_for_dv(tmp_path):
    """DV and OpenCV read a colour frame as BGR: a pure red RGB frame is (0, 0, 255) in the file."""
    import dv_processing as dv

    red = np.zeros((H, W, 3), np.uint8)
    red[..., 0] = 255
    path = write_aedat4(tmp_path / "red.aedat4", empty_events(), [CameraFrame(red, 10_000, 10_000)], W, H)
    frame = dv.io.MonoCameraRecording(str(path)).getNextFrame()
    assert frame.image[0, 0].tolist() == [0, 0, 255] and frame.timestamp == 0  # start of exposure, no shift


def test_bad_input_is_named(tmp_path):
    events, frames = synthetic_stream(np.random.default_rng(2), duration_us=50_000)
    with pytest.raises(ValueError, match=r"\.aedat4"):
        write_aedat4(tmp_path / "x.dat", events, frames, W, H)
    backwards = events[::-1].copy()
    with pytest.raises(ValueError, match="backwards"):
        write_aedat4(tmp_path / "b.aedat4", backwards, frames, W, H)
    with pytest.raises(ValueError, match="outside the sensor"):
        write_aedat4(tmp_path / "c.aedat4", events, frames, 100, H)
    with pytest.raises(ValueError, match="does not exist"):
        read_aedat4(tmp_path / "missing.aedat4")
    (tmp_path / "junk.aedat4").write_bytes(b"not a file")
    with pytest.raises(ValueError, match="not a readable AEDAT4"):
        read_aedat4(tmp_path / "junk.aedat4")
    # a valid version line then garbage: dv-processing's message carries a 30-line native stack
    (tmp_path / "torn.aedat4").write_bytes(b"#!AER-DAT4.0\r\n" + np.random.default_rng(0).bytes(5000))
    with pytest.raises(ValueError, match="not a readable AEDAT4") as raised:
        read_aedat4(tmp_path / "torn.aedat4")
    assert "Stacktrace" not in str(raised.value) and "\n" not in str(raised.value)
    assert "End-Of-File" in str(raised.value)


def test_a_sim_rollout_exports_exactly(tmp_path):
    """A few steps of the Pick-Place env with the scripted expert, written by the rollout
    observer: the file holds exactly the observations' events and APS frames."""
    import gymnasium as gym

    import evla_sim  # noqa: F401
    from evla_sim.experts import for_env
    from evla_sim.rollout import RolloutObserver, run_episode

    class Keep(RolloutObserver):
        def __init__(self):
            self.events, self.frames = [], []

        def on_reset(self, step):
            self.on_step(step)

        def on_step(self, step):
            self.events.append(np.array(step.obs["events"]))
            self.frames.append((step.obs["image"].copy(), step.info["t_us"]))

    env = gym.make("EVLA/PickPlace-v0", max_renders_per_step=2, bayer=False)  # monochrome: recorded as such
    try:
        keep = Keep()
        path = tmp_path / "episode.aedat4"
        writer = Aedat4EpisodeWriter(path, 10_000, bayer=False)
        run_episode(env, for_env(env), seed=0, max_steps=6, observers=[keep, writer])
    finally:
        env.close()
    rec = read_aedat4(path)
    assert rec.bayer is False
    from evla_sim.real.camera import Aedat4Replay

    replay = Aedat4Replay(path)
    replay.start()
    assert replay.info.bayer is False and replay.info.exposure_s == 0.01
    events = np.concatenate(keep.events)
    assert events.size > 0 and np.array_equal(rec.events, events)
    assert [f.t_us for f in rec.frames] == [t for _, t in keep.frames]
    assert all(np.array_equal(f.image, img) for f, (img, _) in zip(rec.frames, keep.frames, strict=True))
