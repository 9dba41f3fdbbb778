"""Re-simulate a stored DVS event stream under a lower scene illuminance: its extra shot noise.

The DVS pixel responds to the log of its illuminance I (lux of pixel illuminance, radiance x
scene lux plus the dark floor ``dark_lux``), so a scene's signal events barely change with the
light while the photoreceptor bandwidth stays above the motion (``DvsConfig``); what changes is
the shot noise, a Poisson process per pixel of rate

    rate(I) = shot_noise_hz_at_1lux / I x fc / (fc + shot_noise_knee_hz),  fc = min(cutoff_hz_per_lux x I, cutoff_max_hz)

(the simulator's own, :mod:`evla_sim.sensors._dvs_kernels`), which rises as the light falls.
Events recorded at ``source_lux`` already hold the noise of rate(I_source); the stream at
``target_lux < source_lux`` holds, in addition, a Poisson process of rate
rate(I_target) - rate(I_source) per pixel (the superposition of independent Poisson processes
is one), which :func:`extra_noise_rate_hz` gives and :func:`noise_events` draws.

The pixel illuminance comes from the APS frame of the same time, through the inverse of the
APS readout (:func:`evla_sim.sensors.relight.frame_to_lux_seconds`: the exposure's lux seconds of
radiance x scene lux, divided by the exposure time), with each pixel's RGGB channel under the
colour filter (the DVS pixel sees the channel its APS pixel digitised) or the luminance of the
three channels without it (the DVS's own luminance weights). A black-clipped APS pixel (value 0)
lay anywhere below the black level; it is taken at the middle of that interval (a uniform
prior), since 0 would give it the dark floor's noise at both lux and so no extra noise at all.

What this leaves out, each a bound:

* the signal: kept as recorded. At lower light the photoreceptor cutoff falls with I (at
  20 lux ~300 Hz for mid-grey, ~30 Hz at 2 lux) and dark pixels near the ``dark_lux`` floor
  respond less, so the relit stream has slightly more signal events than the camera would give
  at ``target_lux``, most so below ~5 lux;
* the pixel's state: a noise event resets the pixel's reference and starts its refractory
  period (200 us), so the camera's later signal events of that pixel shift; here the signal
  events stay where they were (at the rates here, ~0.2-2 Hz per pixel, a pixel is refractory
  a fraction 4e-5 to 4e-4 of the time);
* polarity: a noise event is ON with probability (d + theta_off) / (theta_on + theta_off), d the
  pixel's contrast; d is not stored, so it is taken uniform between the thresholds (as after a
  reset): ON with probability 1/2.
"""

from __future__ import annotations

import numpy as np

from evla_sim.events.types import EVENT_DTYPE
from evla_sim.sensors._dvs_kernels import LUMA_B, LUMA_G, LUMA_R
from evla_sim.sensors.config import Davis346Config, DvsConfig
from evla_sim.sensors.relight import (
    _check_lux,
    _exposure_window_s,
    _mosaic,
    device_fixed_pattern,
    frame_to_lux_seconds,
)


def shot_noise_rate_hz(illuminance_lux: np.ndarray, dvs: DvsConfig) -> np.ndarray:
    """Each pixel's shot-noise event rate (Hz) at pixel illuminance ``illuminance_lux`` (lux,
    dark floor included, > 0): the module docstring's rate(I), float64 of the input's shape; all
    zero where ``dvs.noise`` is off."""
    intensity = np.asarray(illuminance_lux, np.float64)
    if not dvs.noise:
        return np.zeros_like(intensity)
    fc = np.minimum(dvs.cutoff_hz_per_lux * intensity, dvs.cutoff_max_hz)
    return dvs.shot_noise_hz_at_1lux / intensity * fc / (fc + dvs.shot_noise_knee_hz)


def pixel_illuminance_lux(image: np.ndarray, lux: float, config: Davis346Config, source_lux: float) -> np.ndarray:
    """The illuminance of every DVS pixel (lux, ``dvs.dark_lux`` included), (H, W) float64, of the
    scene in the APS frame ``image`` (recorded at ``source_lux`` by the camera ``config``) when
    lit with ``lux``. Black-clipped pixels are taken at the middle of their interval (module
    docstring). ValueError for a bad frame, camera or lux."""
    _check_lux("source_lux", source_lux)
    _check_lux("lux", lux)
    lux_s = frame_to_lux_seconds(image, config)  # (H, W, 1) under the colour filter, else (H, W, 3)
    values = _mosaic(image) if config.bayer else image
    aps, pattern = config.aps, device_fixed_pattern(config)
    exposure_s = _exposure_window_s(aps)
    dark_e = aps.dark_current_e_per_s * exposure_s
    below_black_e = np.maximum(aps.black_level_dn / aps.conversion_gain_dn_per_e - dark_e - pattern.dsnu_e, 0.0)
    clipped = values == 0
    lux_s = np.where(clipped, 0.5 * below_black_e / pattern.electrons_per_lux_s, lux_s)
    if config.bayer:
        radiance_lux = lux_s[:, :, 0]
    else:
        radiance_lux = LUMA_R * lux_s[:, :, 0] + LUMA_G * lux_s[:, :, 1] + LUMA_B * lux_s[:, :, 2]
    return np.asarray(radiance_lux, np.float64) / exposure_s * (float(lux) / float(source_lux)) + config.dvs.dark_lux


def extra_noise_rate_hz(image: np.ndarray, source_lux: float, target_lux: float, config: Davis346Config) -> np.ndarray:
    """Per pixel (H, W) float64, Hz: the shot-noise rate the camera ``config`` adds to the events
    of ``image``'s scene when the light falls from ``source_lux`` to ``target_lux``,
    rate(I_target) - rate(I_source), never negative (0 everywhere where ``target_lux >=
    source_lux``: relighting never removes events). ValueError for a bad frame, camera or lux."""
    _check_lux("target_lux", target_lux)
    source = pixel_illuminance_lux(image, source_lux, config, source_lux)
    if target_lux >= source_lux:
        return np.zeros_like(source)
    dark = config.dvs.dark_lux
    target = (source - dark) * (float(target_lux) / float(source_lux)) + dark
    return np.maximum(shot_noise_rate_hz(target, config.dvs) - shot_noise_rate_hz(source, config.dvs), 0.0)


def noise_events(
    rate_hz: np.ndarray,
    t_start_us: int,
    t_end_us: int,
    rng: np.random.Generator,
    max_events: int | None = None,
) -> np.ndarray:
    """Events of independent Poisson processes of the per-pixel rates ``rate_hz`` ((H, W) Hz,
    finite, >= 0) in the interval (``t_start_us``, ``t_end_us``] (microseconds), sorted by time,
    each ON or OFF with probability 1/2 (module docstring); with ``max_events``, only the
    newest ``max_events`` of them (drawn backwards from ``t_end_us``, so a long interval costs
    no more than that). Times are whole microseconds (floored). ``rng`` draws everything: the
    same generator state gives the same events."""
    rate = np.asarray(rate_hz, np.float64)
    if rate.ndim != 2 or not np.all(np.isfinite(rate)) or np.any(rate < 0):
        raise ValueError(f"rate_hz must be an (H, W) array of finite rates >= 0 (Hz); got shape {rate.shape}")
    if max_events is not None and (not isinstance(max_events, (int, np.integer)) or max_events < 0):
        raise ValueError(f"max_events must be None or an integer >= 0; got {max_events!r}")
    span_s = (int(t_end_us) - int(t_start_us)) * 1e-6
    total_hz = float(rate.sum())
    if span_s <= 0 or total_hz <= 0 or max_events == 0:
        return np.empty(0, dtype=EVENT_DTYPE)
    if max_events is None:
        n = int(rng.poisson(total_hz * span_s))
        ages_s = np.sort(rng.random(n) * span_s)[::-1]  # time before t_end, newest last
    else:  # backwards from t_end: the newest events of the process, at most max_events of them
        ages_s = np.cumsum(rng.standard_exponential(int(max_events)) / total_hz)[::-1]
        ages_s = ages_s[ages_s < span_s]
    t = int(t_end_us) - np.floor(ages_s * 1e6).astype(np.int64)
    cdf = np.cumsum(rate.reshape(-1))
    pixel = np.minimum(np.searchsorted(cdf, rng.random(t.size) * cdf[-1], side="right"), cdf.size - 1)
    events = np.empty(t.size, dtype=EVENT_DTYPE)
    width = rate.shape[1]
    events["x"], events["y"], events["t"] = pixel % width, pixel // width, t
    events["p"] = np.where(rng.random(t.size) < 0.5, 1, -1)
    return events
