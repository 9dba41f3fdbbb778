"""The adapter's image dropout with dark frames: the training cache holds, for an adapter config
with ``image_dropout > 0``, each frame relit to low light (``dark_dropout_lux``) from its
episode's recorded lux through the dataset's camera; they are darker than the lit frames but not
all zero at 20 lux; a training step with ``image_dropout=1.0`` feeds them to the encoder, and a
batch without them still gets black frames (an old cache, LeRobot's own trainer)."""

import re

import numpy as np
import pytest
import torch

from evla_sim.data import IMAGE_KEY, STATE_KEY
from evla_sim.policies.evla.configuration_evla import DARK_IMAGE_KEY, EvlaConfig
from evla_sim.policies.evla.modeling_evla import EvlaModel, EvlaPolicy
from evla_sim.policies.evla.processor_evla import make_evla_pre_post_processors, observation_to_model_input
from evla_sim.sensors.relight import relight_aps_frame
from evla_sim.train.cache import CACHE_FORMAT, DatasetError, build_cache
from evla_sim.train.dark_frames import DARK_FRAME_SEED, dark_frame_source
from evla_sim.train.loop import train

from .dark_dataset import LUX, TINY, adapter, camera_of, record_demo

REPO = "evla-sim/dark-dropout-test"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """One Pick-Place demonstration at 200 lux, 86x64 Bayer frames (~220 frames)."""
    torch.set_num_threads(1)
    return record_demo(tmp_path_factory.mktemp("dark") / "demos", REPO)


def test_the_cache_holds_dark_frames_for_the_adapter(dataset, tmp_path):
    cache = build_cache(dataset, adapter(dataset), tmp_path / "cache", progress=False)
    lit = np.asarray(cache.images[IMAGE_KEY], np.float64)
    assert CACHE_FORMAT == 3 and cache.dark is not None and cache.dark.shape == lit.shape
    assert cache.dark.dtype == np.uint8
    info = cache.manifest["dark_frames"]
    assert info == {"key": DARK_IMAGE_KEY, "lux": [2.0, 25.0], "seed": DARK_FRAME_SEED}
    made = cache.manifest["datasets"][0]["dark_frames"]
    assert made["source"] == "relit" and made["bayer"] is True and made["episode_lux"] == [LUX]
    assert 2.0 <= made["mean_lux"] <= 25.0
    assert cache.dark.mean() < 0.1 * lit.mean()  # 2-25 lux from 200: mostly black-clipped
    assert np.all(cache.dark.reshape(len(cache), -1).mean(1) <= lit.reshape(len(cache), -1).mean(1))
    batch = cache.batch(np.array([5, 1]))
    assert torch.equal(batch[DARK_IMAGE_KEY], torch.from_numpy(cache.dark[[5, 1]].astype(np.float32) / 255))

    other = build_cache(dataset, adapter(dataset, dark_dropout_lux=[20.0, 20.0]), tmp_path / "cache", progress=False)
    assert other.path != cache.path  # the lux range is part of the key
    for config in (adapter(dataset, image_dropout=0.0), EvlaConfig(**TINY, fusion="image")):
        none = build_cache(dataset, config, tmp_path / "cache", progress=False)
        assert none.dark is None and none.manifest["dark_frames"] is None and DARK_IMAGE_KEY not in none.batch([0])
    same = build_cache(dataset, adapter(dataset, image_dropout=1.0), tmp_path / "cache", progress=False)
    assert same.path == cache.path  # the dropout rate does not change what is cached


def test_dark_frames_at_20_lux_are_the_relit_frames_not_black(dataset, tmp_path):
    """At 20 lux the frames are mostly black-clipped but not all zero, and each is exactly
    the relit decoded frame through observation_to_model_input (episode 0's generator)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    config = adapter(dataset, dark_dropout_lux=[20.0, 20.0])
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    lit = np.asarray(cache.images[IMAGE_KEY], np.float64)
    dark = np.asarray(cache.dark, np.float64)
    assert 0 < dark.mean() < 0.05 * lit.mean()
    assert (dark > 0).mean() > 0.001 and (dark.reshape(len(cache), -1).max(1) > 0).mean() > 0.25  # ~0.4 %, ~48 %

    ds = LeRobotDataset(REPO, root=dataset)
    rng = np.random.default_rng([DARK_FRAME_SEED, 0, 0])
    camera = camera_of(dataset)
    for i in range(3):  # frames 0, 1, 2 of episode 0, in order: the generator's stream
        item = ds[i]
        image = (item[IMAGE_KEY].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        lux = rng.uniform(20.0, 20.0)
        relit = relight_aps_frame(image, LUX, lux, rng, camera)
        obs = {"image": relit, "event_frame": image, "state": item[STATE_KEY].numpy()}  # the event frame is unused
        want = observation_to_model_input(obs, config)[IMAGE_KEY]
        assert torch.equal(cache.batch([i])[DARK_IMAGE_KEY][0], want), i


def _encoder_inputs(policy: EvlaPolicy) -> list[torch.Tensor]:
    seen: list[torch.Tensor] = []
    policy.model.encoder.register_forward_pre_hook(lambda _module, args: seen.append(args[0].detach().clone()))
    return seen


def test_a_full_dropout_step_uses_the_dark_frames(dataset, tmp_path, monkeypatch):
    config = adapter(dataset, image_dropout=1.0)
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    policy = EvlaPolicy(config)
    pre, _ = make_evla_pre_post_processors(config, cache.stats)
    lit_up = np.flatnonzero(cache.dark.reshape(len(cache), -1).max(1) > 0)[:8]  # dark frames that are not black
    assert len(lit_up) == 8
    batch = pre(cache.batch(lit_up))
    assert DARK_IMAGE_KEY in batch  # the pre-processor keeps it
    seen = _encoder_inputs(policy)
    policy.train()
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["image_dropped"] == 1.0 and info["dark_frames"] == 1.0
    assert torch.equal(seen[-1], batch[DARK_IMAGE_KEY]) and not torch.equal(seen[-1], batch[IMAGE_KEY])

    old = {k: v for k, v in batch.items() if k != DARK_IMAGE_KEY}  # an old cache, LeRobot's trainer
    _, info = policy.forward(old)
    assert info["dark_frames"] == 0.0 and not seen[-1].any()
    with pytest.raises(ValueError, match=DARK_IMAGE_KEY):
        policy.forward({**batch, DARK_IMAGE_KEY: batch[DARK_IMAGE_KEY][:, :, :4]})
    policy.eval()
    policy.predict_action_chunk(batch)
    assert torch.equal(seen[-1], batch[IMAGE_KEY])  # no dropout outside training

    calls = []  # the training loop passes the dark frames through to the model
    features = EvlaModel.features

    def spy(self, b, drop_image=None, drop_events=None, fusion_energy=False):
        calls.append(DARK_IMAGE_KEY in b and drop_image is not None and bool(drop_image.all()))
        return features(self, b, drop_image, drop_events, fusion_energy)

    monkeypatch.setattr(EvlaModel, "features", spy)
    result = train(cache, config, tmp_path / "run", steps=2, batch_size=8, checkpoint_every=10, progress=False)
    assert calls == [True, True] and all(np.isfinite(result.losses))


def test_the_overlays_dark_twin_is_the_same_events_over_the_relit_frame(dataset, tmp_path):
    """``overlay_image_dropout``: the cache holds, per frame, the window's events painted over the
    frame relit at 20 lux, exactly as the env path would paint them over that frame; a training
    step with dropout 1 feeds them to the encoder, and a batch without them is refused (a black
    frame would drop the events too)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from evla_sim.data import EventStore
    from evla_sim.events import EventFrameBuilder
    from evla_sim.policies.evla.configuration_evla import OVERLAY_KEY
    from evla_sim.robot import step_time_us

    spec = adapter(dataset).event_frame
    config = EvlaConfig(
        **TINY, fusion="overlay", event_frame=spec, overlay_image_dropout=1.0, dark_dropout_lux=[20.0, 20.0]
    )
    cache = build_cache(dataset, config, tmp_path / "cache", progress=False)
    assert cache.manifest["dark_frames"] == {
        "key": DARK_IMAGE_KEY,
        "lux": [20.0, 20.0],
        "seed": DARK_FRAME_SEED,
        "overlay": True,
    }
    plain = build_cache(
        dataset, EvlaConfig(**TINY, fusion="overlay", event_frame=spec), tmp_path / "cache", progress=False
    )
    assert plain.dark is None and plain.path != cache.path
    np.testing.assert_array_equal(cache.images[OVERLAY_KEY], plain.images[OVERLAY_KEY])  # the lit overlays stay

    ds = LeRobotDataset(REPO, root=dataset)
    rng = np.random.default_rng([DARK_FRAME_SEED, 0, 0])
    camera, store = camera_of(dataset), EventStore(dataset)
    for i in range(3):  # frames 0, 1, 2 of episode 0, in order: the generator's stream
        item = ds[i]
        image = (item[IMAGE_KEY].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8)
        relit = relight_aps_frame(image, LUX, rng.uniform(20.0, 20.0), rng, camera)
        builder = EventFrameBuilder(config.event_frame_spec, 64, 86, True)
        builder.append(store.until_item(item))
        obs = {"image": relit, "state": item[STATE_KEY].numpy()}
        obs["overlay"] = builder.overlay(relit, step_time_us(int(item["frame_index"])))
        want = observation_to_model_input(obs, config)[OVERLAY_KEY]
        assert torch.equal(cache.batch([i])[DARK_IMAGE_KEY][0], want), i
    assert cache.dark.mean() < 0.2 * cache.images[OVERLAY_KEY].mean()

    policy = EvlaPolicy(config)
    pre, _ = make_evla_pre_post_processors(config, cache.stats)
    batch = pre(cache.batch(np.arange(8)))
    seen = _encoder_inputs(policy)
    policy.train()
    _, info = policy.forward(batch)
    assert info["image_dropped"] == 1.0 and torch.equal(seen[-1], batch[DARK_IMAGE_KEY])
    with pytest.raises(ValueError, match=r"overlay_image_dropout needs the batch's"):
        policy.forward({k: v for k, v in batch.items() if k != DARK_IMAGE_KEY})
    with pytest.raises(ValueError, match=r"overlay_image_dropout=0.5 applies to fusion='overlay' only"):
        adapter(dataset, overlay_image_dropout=0.5)


def test_a_dataset_without_a_simulated_sensor_gets_black_dark_frames(tmp_path):
    real = {"sensor": {"width": 346, "height": 260, "bayer": True, "exposure_s": 0.01, "source": "replay"}}
    camera, lux, reason = dark_frame_source(tmp_path, real)
    assert camera is None and lux == {} and "no simulated sensor" in reason
    with pytest.raises(DatasetError, match="is not a camera"):
        dark_frame_source(tmp_path, {"sensor": {"width": -1, "aps": {}, "dvs": {}}})


@pytest.mark.parametrize("bad", [[25.0, 2.0], [0.0, 5.0], [2.0], "2-25", [2.0, float("nan")], [True, 3.0], None])
def test_a_bad_dark_lux_range_is_named(bad):
    with pytest.raises(
        ValueError, match=rf"EvlaConfig.dark_dropout_lux must be \[low, high\] .*got {re.escape(repr(bad))}"
    ):
        EvlaConfig(**TINY, fusion="adapter", dark_dropout_lux=bad)
