"""The DVS filter gain's float32 expm1: fdlibm's bits, within 1 ulp, the same on every x86-64 target."""

import os
import platform
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from evla_sim.sensors import _filter_gain
from evla_sim.sensors._filter_gain import filter_gain

from .helpers import camera


def _expm1(x: np.ndarray) -> np.ndarray:
    """The kernel's expm1 of float32 x <= 0, through ``filter_gain`` with the factor -1 (the
    product -x * -1 and the final negation are exact)."""
    gain = np.empty_like(x)
    filter_gain(-x, np.float32(-1.0), gain)
    return -gain


def _numpy_calls_the_c_librarys_expm1f() -> bool:
    """numpy's float32 expm1 is the C library's ``expm1f`` unless numpy dispatches to Intel's
    SVML (AVX-512 SKX builds); on glibc that is fdlibm's algorithm."""
    from numpy._core._multiarray_umath import __cpu_features__

    return platform.libc_ver()[0] == "glibc" and not __cpu_features__.get("AVX512_SKX", False)


def _negative_floats(stride: int) -> np.ndarray:
    """Every ``stride``-th float32 from -0 down to -32 (bit patterns), and every float32 within 64 ulp
    of each of the algorithm's thresholds."""
    sweep = np.arange(0x80000000, 0xC2000000, stride, dtype=np.uint32).view(np.float32)
    edges = [
        _filter_gain.HALF_LN2,
        _filter_gain.THREE_HALVES_LN2,
        _filter_gain.SATURATION,
        _filter_gain.TINY,
        np.float32(np.log(2.0)),
    ]
    near = [(np.arange(-64, 65, dtype=np.int64) + int(np.float32(e).view(np.uint32))).astype(np.uint32) for e in edges]
    near = -np.concatenate(near).view(np.float32)
    return np.concatenate([sweep, near, np.float32([-0.0, -np.inf])])


@pytest.mark.skipif(not _numpy_calls_the_c_librarys_expm1f(), reason="numpy's expm1 is not glibc's expm1f here")
def test_expm1_is_bit_for_bit_the_c_librarys_expm1f():
    # the whole negative range was checked once, all 1.1e9 floats down to -32; here every 97th
    x = _negative_floats(97)
    out = _expm1(x)
    mismatch = out.view(np.uint32) != np.expm1(x).view(np.uint32)
    assert not mismatch.any(), f"{mismatch.sum()} of {x.size} differ, e.g. at {x[mismatch][:5]}"


def test_expm1_is_within_one_ulp_of_the_exact_value():
    x = _negative_floats(1009)
    out = _expm1(x)
    exact = np.expm1(x.astype(np.float64))
    ulp = np.spacing(np.abs(exact.astype(np.float32)))
    assert np.all(np.abs(out - exact) <= ulp)
    assert out[-1] == -1.0 and out[-2] == 0.0  # expm1(-inf) = -1, expm1(-0) = -0
    assert np.signbit(out[-2])


def test_filter_gain_is_one_minus_exp_of_the_cutoff_times_the_interval():
    cutoff_hz = np.float32([1e-3, 0.5, 13.5, 300.0, 3000.0, 1e6])
    out = np.empty_like(cutoff_hz)
    dt_s = 1 / 240
    filter_gain(cutoff_hz, np.float32(-2 * np.pi * dt_s), out)
    np.testing.assert_allclose(out, 1 - np.exp(-2 * np.pi * cutoff_hz.astype(np.float64) * dt_s), rtol=2e-7)
    assert out[-1] == 1.0 and 0 < out[0] < 1e-4  # a fast pixel follows its input, a slow one barely moves


_SCENE_HASH = textwrap.dedent(
    """
    import hashlib
    import numpy as np
    from evla_sim.sensors import Davis346, Davis346Config
    from evla_sim.sensors.synthetic import MovingTexture
    t = np.sort(np.r_[np.round(np.arange(0, 0.25e6 + 1, 1e6 / 240)), 3_000, 70_500]).astype(np.int64)
    frames = MovingTexture(velocity_px_per_s=(45.0, 15.0), seed=0).frames(t)
    h = hashlib.sha256()
    for lux in (200, 20, 2):
        reading = Davis346(Davis346Config(), np.random.default_rng(1)).feed(frames, t, lux)
        h.update(reading.events.tobytes())
        for frame in reading.frames:
            h.update(frame.image.tobytes())
    print(h.hexdigest())
    """
)


@pytest.mark.slow
@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="compares x86-64 code generation targets")
def test_sensor_output_is_the_same_for_every_numba_target(tmp_path):
    """The DVS and APS kernels compiled for a bare x86-64 (SSE2, no FMA) give the same events and
    frames as compiled for this CPU: the sensor's output does not depend on the vector width."""
    script = _SCENE_HASH
    here = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    env = dict(os.environ, NUMBA_CPU_NAME="x86-64", NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    generic = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True, env=env)
    assert generic.stdout.strip() == here.stdout.strip() != ""


def test_dvs_filter_gain_is_numpys_expm1_on_the_same_product():
    """The gain the DVS uses at a step equals the numpy expression it replaced."""
    cam = camera(seed=0)
    frame = np.full((260, 346, 3), 0.4, np.float32)
    cam.dvs.step(frame, 0, 20.0)
    cutoff = cam.dvs._cutoff_hz.reshape(-1)
    factor = np.float32(-2.0 * np.pi * 4167e-6)
    out = np.empty_like(cutoff)
    filter_gain(cutoff, factor, out)
    expected = -np.expm1(cutoff * factor)
    if _numpy_calls_the_c_librarys_expm1f():
        assert np.array_equal(out.view(np.uint32), expected.view(np.uint32))
    else:
        np.testing.assert_allclose(out, expected, rtol=3e-7)
    assert np.isfinite(out).all() and (out > 0).all() and (out < 1).all()
