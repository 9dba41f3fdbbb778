"""The DAVIS346 active-pixel frames: exposure integration and readout.

:class:`ExposureIntegrator` integrates the radiance stream over each frame's exposure window
(exposure blur: every radiance frame inside the window contributes in proportion to its share of
it, with linear interpolation between frames). :func:`readout` turns the integrated illuminance
into an 8-bit RGB frame through the sensor's noise and ADC chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evla_sim.events.bayer import demosaic
from evla_sim.sensors import _kernels
from evla_sim.sensors.config import ApsConfig


@dataclass(frozen=True)
class FixedPattern:
    """Per-pixel device non-uniformities: PRNU gain (mean 1) and DSNU offset (electrons)."""

    prnu_gain: np.ndarray | None
    dsnu_e: np.ndarray | None

    @classmethod
    def draw(cls, config: ApsConfig, shape: tuple[int, ...], device_rng: np.random.Generator):
        if not config.fixed_pattern_noise:
            return cls(None, None)
        gain = (1.0 + config.prnu_sigma * device_rng.standard_normal(shape)).astype(np.float32)
        # a pixel's dark offset cannot be negative electrons: documented clamp of the draw at 0
        dsnu = np.maximum(config.dsnu_sigma_e * device_rng.standard_normal(shape), 0.0).astype(np.float32)
        return cls(gain, dsnu)


@dataclass(frozen=True)
class ApsFrame:
    """One APS frame: ``image`` (H, W, 3) uint8 and its exposure window in microseconds."""

    image: np.ndarray
    t_start_us: int
    t_end_us: int

    @property
    def exposure_s(self) -> float:
        return (self.t_end_us - self.t_start_us) * 1e-6


def readout(
    exposure_lux_s: np.ndarray,
    exposure_s: float,
    config: ApsConfig,
    pattern: FixedPattern,
    rng: np.random.Generator,
    bayer: bool,
) -> np.ndarray:
    """Digitise one exposure: (H, W, 3) or Bayer (H, W, 1) lux-seconds -> (H, W, 3) uint8 RGB.

    electrons = lux_s x electrons_per_lux_s x PRNU + dark_current x exposure + DSNU, then shot
    noise (Poisson; a Gaussian of equal mean and variance above ``gaussian_shot_above_e``
    electrons, where the Poisson skew is already under 0.25), Gaussian read noise, clipping at
    the full well, conversion gain, 10-bit ADC (codes 0..1023), black-level subtraction (codes
    below the black level read 0: black clipping) and scaling of the remaining range to 0..255.
    Bayer frames are demosaiced after the ADC.
    """
    shape = exposure_lux_s.shape
    prnu = pattern.prnu_gain if pattern.prnu_gain is not None else np.ones(shape, np.float32)
    dsnu = pattern.dsnu_e if pattern.dsnu_e is not None else np.zeros(shape, np.float32)
    scaled = np.empty(shape, dtype=np.float32)
    _kernels.aps_readout(
        exposure_lux_s, config.electrons_per_lux_s, prnu, dsnu,
        config.dark_current_e_per_s * exposure_s, config.noise, config.read_noise_e,
        config.gaussian_shot_above_e, config.full_well_e, config.conversion_gain_dn_per_e,
        float(config.adc_max_dn), config.black_level_dn,
        255.0 / (config.adc_max_dn - config.black_level_dn), rng, scaled,
    )
    if bayer:
        scaled = demosaic(scaled[:, :, 0])
    np.rint(scaled, out=scaled)
    np.clip(scaled, 0.0, 255.0, out=scaled)
    return scaled.astype(np.uint8)


class ExposureIntegrator:
    """Integrates the illuminance of a radiance stream over the exposure of each APS frame.

    Frames end on a fixed clock: at ``t_first + k * frame_period`` (k = 0, 1, ...), where
    ``t_first`` is the time of the first radiance frame after a reset; frame k's exposure window
    is [end - exposure, end]. The scene before the first radiance frame is taken to be static
    (equal to that frame), so frame 0 is available at once. Exposure may exceed the frame period
    (windows then overlap); memory holds one running integral plus one snapshot per open window,
    (exposure / period + 1) arrays of (H, W, C) float64.
    """

    def __init__(self, config: ApsConfig, shape: tuple[int, ...], bayer: bool):
        self.config = config
        self.bayer = bayer
        self.shape = shape
        self._integral = np.zeros(shape)  # lux seconds since t_first
        self.reset()

    def reset(self) -> None:
        self._integral.fill(0.0)
        self._t_first: int | None = None
        self._t_prev: int | None = None
        self._frame_prev: np.ndarray | None = None
        self._lux_prev = 0.0
        self._first_frame: np.ndarray | None = None
        self._first_lux = 0.0
        self._next_k = 0
        self._snapshots: dict[int, np.ndarray] = {}  # frame index -> integral at window start

    def _end_us(self, k: int) -> int:
        return self._t_first + int(round(k * self.config.frame_period_us))

    def _start_us(self, k: int) -> int:
        return self._end_us(k) - int(round(self.config.exposure_s * 1e6))

    def _pre_start(self, k: int) -> np.ndarray:
        """Integral at a window start before t_first (negative: the held first frame)."""
        held = np.zeros(self.shape)
        tau_s = (self._start_us(k) - self._t_first) * 1e-6
        _kernels.integrate_segment(held, self._first_frame, self._first_frame,
                                   self._first_lux, self._first_lux, 1.0, self.bayer, -tau_s)
        held *= -1.0
        return held

    def push(self, frame: np.ndarray, t_us: int, lux: float) -> list[tuple[int, int, np.ndarray]]:
        """Take the next radiance frame; return the windows that closed: (start_us, end_us,
        integrated lux-seconds)."""
        t_us = int(t_us)
        closed = []
        if self._t_first is None:
            self._t_first = self._t_prev = t_us
            self._first_frame = frame.copy()
            self._first_lux = float(lux)
        else:
            t0 = self._t_prev
            dt_s = (t_us - t0) * 1e-6
            # snapshots for windows that open inside (t0, t_us]
            k = self._next_k
            while self._start_us(k) <= t_us:
                start = self._start_us(k)
                if start > t0 and k not in self._snapshots:
                    snap = self._integral.copy()
                    _kernels.integrate_segment(snap, self._frame_prev, frame, self._lux_prev,
                                               float(lux), dt_s, self.bayer, (start - t0) * 1e-6)
                    self._snapshots[k] = snap
                k += 1
            # windows that close inside (t0, t_us]: integral at their end
            ends = []
            k = self._next_k
            while self._end_us(k) <= t_us:
                ends.append(k)
                k += 1
            for k in ends:
                end = self._end_us(k)
                if end == t_us:
                    continue  # computed after the full segment below
                at_end = self._integral.copy()
                _kernels.integrate_segment(at_end, self._frame_prev, frame, self._lux_prev,
                                           float(lux), dt_s, self.bayer, (end - t0) * 1e-6)
                closed.append((k, at_end))
            _kernels.integrate_segment(self._integral, self._frame_prev, frame, self._lux_prev,
                                       float(lux), dt_s, self.bayer, dt_s)
            if ends and self._end_us(ends[-1]) == t_us:
                closed.append((ends[-1], self._integral.copy()))
        if self._t_first == t_us:  # frame 0 closes at once
            closed.append((0, self._integral.copy()))
        self._t_prev = t_us
        self._frame_prev = frame.copy()  # the caller may reuse its buffer
        self._lux_prev = float(lux)
        results = []
        for k, at_end in closed:
            start = self._snapshots.pop(k, None)
            if start is None:
                start = self._pre_start(k)
            results.append((self._start_us(k), self._end_us(k), at_end - start))
            self._next_k = k + 1
        return results
