"""The numba DVS agrees with the independent naive numpy converter where their models coincide
(no noise, transparent photoreceptor, no refractory period)."""

import numpy as np

from evla_sim.bench.perf.naive_sensor import NaiveDvs
from evla_sim.sensors import DvsConfig
from evla_sim.sensors.synthetic import MovingTexture

from .helpers import H, W, camera


def test_dvs_matches_the_naive_reference_converter():
    cfg = DvsConfig(noise=False, refractory_us=0, cutoff_hz_per_lux=1e9, cutoff_max_hz=1e12)
    cam = camera(dvs=cfg)
    naive = NaiveDvs(*cam.thresholds, np.random.default_rng(0), dark_lux=cfg.dark_lux)
    t = np.arange(0, 100_001, 4_000)
    frames = MovingTexture(velocity_px_per_s=(40.0, 10.0)).frames(t)
    ours = cam.feed(frames, t, 50).events
    theirs = np.concatenate([naive.step(f, int(ti), 50) for f, ti in zip(frames, t)])
    assert ours.size > 50_000
    assert abs(ours.size - theirs.size) < 1e-3 * theirs.size  # float32 vs float64 logs

    def per_pixel(events):
        return np.bincount(events["y"].astype(int) * W + events["x"], minlength=H * W)

    same = per_pixel(ours) == per_pixel(theirs)
    assert same.mean() > 0.995
    # where the counts agree, the ON/OFF split and the timestamps agree too (within 1 us, up to
    # a few us where a tiny float32 log slope makes the crossing time sensitive)
    key = lambda e: np.lexsort((e["t"], e["y"].astype(int) * W + e["x"]))
    mask_ours = same[ours["y"].astype(int) * W + ours["x"]]
    mask_theirs = same[theirs["y"].astype(int) * W + theirs["x"]]
    a, b = ours[mask_ours], theirs[mask_theirs]
    a, b = a[key(a)], b[key(b)]
    np.testing.assert_array_equal(a["p"], b["p"])
    dt = np.abs(a["t"] - b["t"])
    assert np.quantile(dt, 0.999) <= 1 and dt.max() <= 10
