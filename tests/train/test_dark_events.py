"""The adapter's dark events (``dark_events=True``): the training cache holds, beside each dark
frame, the event frame of the same lux (the recorded window plus the DVS's extra shot noise
there, :mod:`evla_sim.sensors.relight_events`), exactly as rebuilt by hand from the dataset's
raw events; the dark frames themselves stay those of a cache without dark events; a dropped
sample feeds both to the encoder; and the config refuses what cannot take dark events."""

import re

import numpy as np
import pytest
import torch

from evla_sim.data import IMAGE_KEY, STATE_KEY
from evla_sim.data.event_files import EventStore
from evla_sim.data.features import EVENTS_INDEX_KEY
from evla_sim.events.spec import EventFrameBuilder, EventFrameSpec
from evla_sim.policies.evla.configuration_evla import DARK_EVENTS_KEY, DARK_IMAGE_KEY, EVENT_FRAME_KEY, EvlaConfig
from evla_sim.policies.evla.modeling_evla import EvlaPolicy
from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors, observation_to_model_frames
from evla_sim.robot import step_time_us
from evla_sim.sensors.relight import relight_aps_frame
from evla_sim.sensors.relight_events import extra_noise_rate_hz, noise_events
from evla_sim.train.cache import build_cache
from evla_sim.train.dark_frames import DARK_FRAME_SEED

from .dark_dataset import LUX, TINY, adapter, camera_of, encoder_inputs, record_demo, recording

REPO = "evla-sim/dark-events-test"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """One Pick-Place demonstration at 200 lux, 86x64 Bayer frames (~220 frames)."""
    torch.set_num_threads(1)
    return record_demo(tmp_path_factory.mktemp("dark_events") / "demos", REPO)


def nonzero_fraction(frames: np.ndarray) -> float:
    return float((frames.reshape(len(frames), -1) > 0).mean())


def test_the_cache_holds_the_dark_frames_event_frames(dataset, tmp_path):
    plain = build_cache(dataset, adapter(dataset), tmp_path / "cache", progress=False)
    cache = build_cache(dataset, adapter(dataset, dark_events=True), tmp_path / "cache", progress=False)
    assert cache.path != plain.path and plain.dark_events is None  # part of the key; off by default
    assert cache.manifest["dark_frames"] == {
        "key": DARK_IMAGE_KEY,
        "lux": [2.0, 25.0],
        "seed": DARK_FRAME_SEED,
        "events": True,
    }
    assert np.array_equal(cache.dark, plain.dark)  # the dark frames do not change
    assert np.array_equal(cache.images[EVENT_FRAME_KEY], plain.images[EVENT_FRAME_KEY])
    assert cache.dark_events.shape == cache.images[EVENT_FRAME_KEY].shape and cache.dark_events.dtype == np.uint8
    made = cache.manifest["datasets"][0]["dark_events"]
    assert made["source"] == "relit shot noise" and made["mean_noise_events_drawn"] > 0
    # 2-25 lux from 200: the noise lights up more pixels than the recorded window alone
    assert nonzero_fraction(cache.dark_events) > 1.2 * nonzero_fraction(cache.images[EVENT_FRAME_KEY])
    batch = cache.batch(np.array([7, 2]))
    assert torch.equal(batch[DARK_EVENTS_KEY], torch.from_numpy(cache.dark_events[[7, 2]].astype(np.float32) / 255))


def test_a_dark_event_frame_is_the_window_plus_the_noise_of_its_frames_lux(dataset, tmp_path):
    """Frames 0-3 of episode 0 rebuilt by hand: the dark frames' generator draws each lux (and
    the relit frame's noise), the events' own generator the noise events, in frame order."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    config = adapter(dataset, dark_events=True, dark_dropout_lux=[20.0, 20.0])
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    ds, camera = LeRobotDataset(REPO, root=dataset), camera_of(dataset)
    spec = EventFrameSpec.from_dict(recording(dataset)["event_frame"])
    builder = EventFrameBuilder(spec, camera.height, camera.width, camera.bayer)
    events = EventStore(dataset).episode(0)
    frames_rng = np.random.default_rng([DARK_FRAME_SEED, 0, 0])
    events_rng = np.random.default_rng([DARK_FRAME_SEED, 0, 0, 1])
    more = 0
    for i in range(4):
        item = ds[i]
        image = (item[IMAGE_KEY].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        lux = frames_rng.uniform(20.0, 20.0)
        relight_aps_frame(image, LUX, lux, frames_rng, camera)  # the dark frame's draws
        a, b = (int(v) for v in item[EVENTS_INDEX_KEY])
        builder.append(np.asarray(events[a:b]))
        t_us = step_time_us(int(item["frame_index"]))
        extra = noise_events(extra_noise_rate_hz(image, LUX, lux, camera), step_time_us(0), t_us, events_rng, 2000)
        obs = {"image": image, "event_frame": builder.frame_with(extra, t_us), "state": item[STATE_KEY].numpy()}
        want = observation_to_model_frames(obs, config)[EVENT_FRAME_KEY].transpose(2, 0, 1)
        assert np.array_equal(cache.dark_events[i], want), i
        more += int((want > 0).sum() - (cache.images[EVENT_FRAME_KEY][i] > 0).sum())
    assert more > 0


def test_a_dropped_sample_feeds_the_dark_events_to_the_encoder(dataset, tmp_path):
    config = adapter(dataset, dark_events=True, image_dropout=1.0)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    pre, _ = make_evla_pre_post_processors(config, cache.stats)
    batch = pre(cache.batch(np.arange(8, 16)))
    assert DARK_EVENTS_KEY in batch and not torch.equal(batch[DARK_EVENTS_KEY], batch[EVENT_FRAME_KEY])
    policy = EvlaPolicy(config)
    seen = encoder_inputs(policy)
    policy.train()
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["image_dropped"] == 1.0 and info["dark_events"] == 1.0
    image, events = seen[-1]  # no random shift in this config: the inputs as cached
    assert torch.equal(image, batch[DARK_IMAGE_KEY]) and torch.equal(events, batch[DARK_EVENTS_KEY])
    with pytest.raises(ValueError, match=DARK_EVENTS_KEY):
        policy.forward({**batch, DARK_EVENTS_KEY: batch[DARK_EVENTS_KEY][:, :, :4]})
    policy.eval()
    policy.predict_action_chunk(batch)
    assert torch.equal(seen[-1][1], batch[EVENT_FRAME_KEY])  # no dropout outside training


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"fusion": "adapter", "dark_events": 1}, "dark_events must be True or False; got 1"),
        ({"fusion": "image", "dark_events": True}, "got fusion='image', image_dropout=0.5"),
        ({"fusion": "adapter", "image_dropout": 0.0, "dark_events": True}, "image_dropout=0.0"),
        (
            {"fusion": "adapter", "dark_events": True, "event_frame": {"window": "fixed_count", "window_size": 2000}},
            "needs a 'recent_count' or 'fixed_duration' event window",
        ),
    ],
)
def test_bad_dark_events_settings_are_named(changes, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        EvlaConfig(**TINY, **changes)


def test_event_dropout_blanks_the_event_frame_of_lit_samples_only(dataset, tmp_path):
    """``event_dropout=1`` with ``image_dropout=0.5``: every sample whose APS frame is kept gets
    an all-zero event frame, every dropped one keeps its (dark) events; 0 draws nothing."""
    config = adapter(dataset, dark_events=True, event_dropout=1.0)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    pre, _ = make_evla_pre_post_processors(config, cache.stats)
    batch = pre(cache.batch(np.arange(8, 40)))
    policy = EvlaPolicy(config)
    seen = encoder_inputs(policy)
    policy.train()
    _, info = policy.forward(batch)
    image, events = seen[-1]
    kept = torch.tensor([torch.equal(image[i], batch[IMAGE_KEY][i]) for i in range(len(image))])
    assert 0 < int(kept.sum()) < len(kept) and info["events_dropped"] == pytest.approx(float(kept.float().mean()))
    assert not events[kept].any()
    assert torch.equal(events[~kept], batch[DARK_EVENTS_KEY][~kept])
    plain = EvlaPolicy(adapter(dataset, dark_events=True))
    plain.train()
    assert "events_dropped" not in plain.forward(batch)[1]


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan"), "0.2", True])
def test_a_bad_event_dropout_is_named(bad):
    with pytest.raises(ValueError, match=re.escape(f"EvlaConfig.event_dropout must be in [0, 1]; got {bad!r}")):
        EvlaConfig(**TINY, fusion="adapter", event_dropout=bad)
    if bad == -0.1:
        with pytest.raises(ValueError, match="event_dropout=0.5 applies to fusion='adapter' only"):
            EvlaConfig(**TINY, fusion="image", event_dropout=0.5)
