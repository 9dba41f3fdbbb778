"""The training cache built by worker processes (``build_cache(workers=2)``) is the in-process
build bit for bit: every array, the dark frames and dark events included, and the manifest's
statistics of how they were drawn."""

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("lerobot")

from evla_sim.train.cache import build_cache
from evla_sim.train.cache_workers import MIN_FRAMES_PER_WORKER, cache_workers
from tests.train.dark_dataset import adapter, record_demo

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Two Pick-Place demonstrations at 200 lux, 86x64 Bayer frames."""
    torch.set_num_threads(1)
    return record_demo(tmp_path_factory.mktemp("cache_workers") / "demos", "evla-sim/test", episodes=2)


def manifest_without_time(cache) -> dict:
    manifest = json.loads((cache.path / "manifest.json").read_text())
    manifest.pop("build_seconds")
    return manifest


def test_two_workers_build_the_in_process_cache_bit_for_bit(dataset, tmp_path):
    config = adapter(dataset, image_dropout=0.5, dark_events=True)
    one = build_cache(dataset, config, tmp_path / "one", progress=False, workers=1)
    two = build_cache(dataset, config, tmp_path / "two", progress=False, workers=2)
    assert one.manifest["episodes"] == 2 and one.dark is not None and one.dark_events is not None
    for key in one.images:
        np.testing.assert_array_equal(one.images[key], two.images[key])
    for name in ("dark", "dark_events", "state", "action", "action_is_pad", "episode_index"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name), err_msg=name)
    assert manifest_without_time(one) == manifest_without_time(two)
    assert one.manifest["datasets"][0]["dark_frames"]["mean_lux"] is not None


def test_the_worker_count_is_checked_and_small_caches_stay_in_process():
    assert cache_workers(None, MIN_FRAMES_PER_WORKER - 1) == 1
    assert cache_workers(3, 10) == 3
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match=f"workers must be a positive integer or None; got {bad!r}"):
            cache_workers(bad, 10_000)
