"""Re-simulate a stored APS frame under another scene illuminance ("relighting").

A DAVIS346 APS frame recorded at ``source_lux`` is turned back into the per-pixel exposure it
integrated (lux seconds of radiance-1.0 illuminance, the unit :func:`evla_sim.sensors.aps.readout`
takes), scaled by ``target_lux / source_lux`` and read out again through the same chain
(:func:`~evla_sim.sensors.aps.readout`: shot, dark and read noise, 10-bit ADC, black clipping),
with the camera's own fixed-pattern noise. The result is the frame the same camera would give of
the same scene at ``target_lux``, e.g. the dark, noisy, black-clipped frame of 2-25 lux from a
frame recorded at 200 lux. The scene illuminance enters the sensor only as a factor of the
exposure (``evla_sim.sensors.davis.Davis346.feed``: the integrator accumulates radiance x lux
x time), so the scaling is exact for a static exposure.

The inverse of the readout (:func:`frame_to_lux_seconds`), per pixel and channel, for an 8-bit
value ``v`` (``ApsConfig``: gain g = ``conversion_gain_dn_per_e`` DN/e-, black level b DN, ADC
maximum A = 1023 DN):

    ADC code     c = v x (A - b) / 255 + b               (the readout's value = (c - b) x 255 / (A - b))
    electrons    e = c / g
    lux seconds  L = max(e - dark_current x exposure - DSNU, 0) / (electrons_per_lux_s x PRNU)

What the inverse cannot know, each documented as a bound:

* noise: the stored frame's shot and read noise is taken as signal. At 100-200 lux, 10 ms, a
  mid-grey pixel holds ~3-6 ke-, so its shot noise is 1.3-1.8 % of the signal; relit to 20 lux
  that is ~8 e- beside the new frame's own ~31 e- (shot and read noise), 6 % of its variance;
* quantisation: an 8-bit step is (A - b) / 255 = 3.9 ADC codes, ~84 e-;
* black clipping: a pixel that reads 0 lay anywhere below the black level (~860 e- with the
  defaults); it is taken as no signal (0 lux s), a lower bound;
* saturation: a pixel that reads 255 reached the full well (or the ADC maximum); it is taken as
  exactly that, a lower bound;
* lossy video: frames decoded from a dataset's video carry its codec's error; it is taken as
  signal like the noise.

Darkening (``target_lux < source_lux``) shrinks all of these by the lux ratio; brightening is
allowed but amplifies them (and black-clipped pixels stay 0 signal), so it is no substitute for
a frame recorded at the higher illuminance.

Colour filter: with ``bayer=True`` (the env's default, the colour DAVIS346 of the paper) each
pixel digitised one RGGB channel and the stored frame is its bilinear demosaic, which keeps every
pixel's own channel (:func:`evla_sim.sensors._aps_kernels.demosaic_to_uint8`), so the mosaic is
read back exactly from the frame and relit as an (H, W, 1) exposure; the readout then demosaics
again. With ``bayer=False`` (``Davis346Config``'s default) the three channels are independent.
The mode must be the one the frame was recorded in: it comes with the camera's
:class:`~evla_sim.sensors.config.Davis346Config`, which has no default here for that reason.

Sources: the readout chain is the simulator's own (:mod:`evla_sim.sensors.aps`, calibrated to
iniVation's DAVIS346 specifications); the photon-transfer view of a pixel (signal electrons
linear in exposure, Poisson shot noise, read noise, offset) is that of the EMVA Standard 1288
("Standard for Characterization of Image Sensors and Cameras", release 4.0, 2021).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from evla_sim.sensors.aps import FixedPattern, _zero_integral, readout
from evla_sim.sensors.config import ApsConfig, Davis346Config


def relight_aps_frame(
    image: np.ndarray,
    source_lux: float,
    target_lux: float,
    rng: np.random.Generator,
    config: Davis346Config,
) -> np.ndarray:
    """The APS frame the camera ``config`` would give of ``image``'s scene at ``target_lux``.

    Args:
        image: (H, W, 3) uint8 RGB APS frame as the camera gave it (``obs["image"]`` of an EVLA
            env, or a dataset's decoded ``observation.images.wrist``), H x W the camera's
            ``height`` x ``width``.
        source_lux: the scene illuminance the frame was recorded at (lux, finite, > 0).
        target_lux: the scene illuminance to re-simulate (lux, finite, > 0). Either direction is
            allowed; see the module docstring for what brightening cannot restore.
        rng: the generator of the new frame's temporal noise (shot, read): the same generator
            state gives the same frame.
        config: the camera the frame was recorded with: its ``bayer`` mode (the env's default is
            True, ``Davis346Config``'s False), its APS settings (exposure, gain, black level,
            noise switches) and its ``device_seed`` (the fixed-pattern noise; the same camera
            unit reads the relit frame).

    Returns:
        (H, W, 3) uint8 RGB frame (demosaiced when ``config.bayer``).

    Raises:
        ValueError: naming the bad argument and its value.

    The stored frame's own noise is taken as signal (at 100-200 lux it is small: module
    docstring), and saturated (255) pixels stay at the full well, a lower bound.
    """
    _check_lux("source_lux", source_lux)
    _check_lux("target_lux", target_lux)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
    lux_s = frame_to_lux_seconds(image, config)
    lux_s *= np.float32(float(target_lux) / float(source_lux))
    exposure_s = _exposure_window_s(config.aps)
    pattern = device_fixed_pattern(config)
    return readout(lux_s, _zero_integral(lux_s.shape), exposure_s, config.aps, pattern, rng, config.bayer)


def frame_to_lux_seconds(image: np.ndarray, config: Davis346Config) -> np.ndarray:
    """The exposure that the camera ``config`` digitised into ``image``: float32 lux seconds
    of radiance-1.0 illuminance per pixel, (H, W, 3), or (H, W, 1) (the RGGB mosaic) when
    ``config.bayer``; the inverse of :func:`~evla_sim.sensors.aps.readout`'s mean response
    (module docstring: formula, and what it cannot recover). ValueError for a wrong ``config``
    or a frame that is not (height, width, 3) uint8."""
    if not isinstance(config, Davis346Config):
        raise ValueError(f"config must be a Davis346Config; got {type(config).__name__}")
    _check_frame(image, config)
    aps = config.aps
    values = _mosaic(image) if config.bayer else image
    code_dn = values.astype(np.float32) * np.float32((aps.adc_max_dn - aps.black_level_dn) / 255.0)
    code_dn += np.float32(aps.black_level_dn)
    electrons = code_dn / np.float32(aps.conversion_gain_dn_per_e)
    pattern = device_fixed_pattern(config)
    dark_e = np.float32(aps.dark_current_e_per_s * _exposure_window_s(aps))
    signal_e = np.maximum(electrons - dark_e - pattern.dsnu_e, np.float32(0.0))
    signal_e[values == 0] = 0.0  # black-clipped: anywhere below the black level, taken as no signal
    return signal_e / pattern.electrons_per_lux_s


@functools.lru_cache(maxsize=4)
def device_fixed_pattern(config: Davis346Config) -> FixedPattern:
    """The per-pixel PRNU gain and DSNU offset of the camera unit ``config`` (``device_seed``):
    exactly those a :class:`~evla_sim.sensors.Davis346` of that configuration draws (it is built
    once per configuration, and cached, to take them)."""
    from evla_sim.sensors.davis import Davis346

    pattern = Davis346(config, rng=np.random.default_rng(0), parallel_readout=False).fixed_pattern
    for array in (pattern.electrons_per_lux_s, pattern.dsnu_e):
        array.flags.writeable = False  # shared by every caller through the cache
    return pattern


def _mosaic(image: np.ndarray) -> np.ndarray:
    """(H, W, 1): each pixel's own RGGB channel, channel (x & 1) + (y & 1), of a demosaiced frame."""
    h, w = image.shape[:2]
    channel = (np.arange(w)[None, :] & 1) + (np.arange(h)[:, None] & 1)
    return np.take_along_axis(image, channel[:, :, None], axis=2)


def _exposure_window_s(aps: ApsConfig) -> float:
    """The exposure of every APS frame (s): the integrator's window, whole microseconds."""
    return round(aps.exposure_s * 1e6) * 1e-6


def _check_lux(name: str, value) -> None:
    ok = (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, (bool, np.bool_))
        and math.isfinite(value)
        and value > 0
    )
    if not ok:
        raise ValueError(f"{name} must be a finite number > 0 (lux); got {value!r}")


def _check_frame(image, config: Davis346Config) -> None:
    want = (config.height, config.width, 3)
    if not isinstance(image, np.ndarray):
        raise ValueError(f"image must be a numpy array (H, W, 3) uint8; got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise ValueError(f"image must be uint8 (an 8-bit APS frame); got dtype {image.dtype}")
    if image.shape != want:
        raise ValueError(f"image must have the camera's shape {want} (height, width, 3); got {image.shape}")
