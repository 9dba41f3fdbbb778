"""The DAVIS346 event pixels: a stateful wrapper around the numba kernels in ``_dvs_kernels``.

State (all cleared by :meth:`DvsSimulator.reset`): the low-passed log intensity, the memorised
reference level, the time of the last event and the hazard left to the next shot-noise event of
every pixel, and the time of the last frame. Noise draws come from counter-based streams keyed
by the episode generator, the frame interval and the pixel, so the output does not depend on
the order pixels are processed in.
Per-pixel thresholds are a device property (drawn from the device seed, not the episode
generator) and survive resets.
"""

from __future__ import annotations

import numpy as np

from evla_sim.events.types import EVENT_DTYPE, empty_events
from evla_sim.sensors import _dvs_kernels
from evla_sim.sensors._filter_gain import filter_gain
from evla_sim.sensors.config import DvsConfig

_NEVER_US = np.iinfo(np.int64).min // 4


def draw_thresholds(config: DvsConfig, height: int, width: int, device_rng: np.random.Generator):
    """Per-pixel (ON, OFF) contrast thresholds in log units, float64 (H, W) each."""
    shape = (height, width)
    on = config.threshold_on + config.threshold_sigma * device_rng.standard_normal(shape)
    off = config.threshold_off + config.threshold_sigma * device_rng.standard_normal(shape)
    return np.maximum(on, config.threshold_min), np.maximum(off, config.threshold_min)


class DvsSimulator:
    """Converts a stream of radiance frames into DVS events.

    Args:
        config: the DVS settings.
        height, width: sensor size in pixels.
        bayer: each pixel sees its RGGB channel (True) or luminance (False).
        thresholds: per-pixel (ON, OFF) thresholds from :func:`draw_thresholds`.
        rng: the generator of the initial pixel states and of the key of the noise streams.
    """

    def __init__(
        self,
        config: DvsConfig,
        height: int,
        width: int,
        bayer: bool,
        thresholds: tuple[np.ndarray, np.ndarray],
        rng: np.random.Generator,
    ):
        self.config = config
        self.height, self.width, self.bayer = height, width, bayer
        self.theta_on, self.theta_off = thresholds
        shape = (height, width)
        n = height * width
        # per-pixel state, flat: float32 where the kernels vectorise, the reference in float64
        # (it accumulates one threshold per event over an episode)
        self._on32 = self.theta_on.astype(np.float32).reshape(-1)
        self._off32 = self.theta_off.astype(np.float32).reshape(-1)
        self._lp_log = np.zeros(n, dtype=np.float32)
        self._lp_prev = np.zeros(n, dtype=np.float32)
        self._ref = np.zeros(n)
        self._last_t = np.full(n, _NEVER_US, dtype=np.int64)
        self._hazard = np.zeros(n, dtype=np.float32)
        self._flags = np.zeros(n, dtype=np.bool_)
        self._active = np.zeros(n, dtype=np.int64)
        self._intensity = np.zeros(shape, dtype=np.float32)
        self._log_buf = np.zeros(shape, dtype=np.float32)
        self._cutoff_hz = np.zeros(shape, dtype=np.float32)
        self._gain = np.zeros(n, dtype=np.float32)  # flat, like the kernels' per-pixel state
        self._out = (  # event buffers, grown when a frame pair has more events than they hold
            np.empty(16_384, np.uint16),
            np.empty(16_384, np.uint16),
            np.empty(16_384, np.int64),
            np.empty(16_384, np.int8),
        )
        self.reset(rng)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Clear all pixel state; the next frame re-initialises the photoreceptors."""
        if rng is not None:
            self.rng = rng
        self._last_t.fill(_NEVER_US)
        self._t_prev: int | None = None

    @property
    def started(self) -> bool:
        return self._t_prev is not None

    def step(self, frame: np.ndarray, t_us: int, lux: float) -> np.ndarray:
        """Take the next radiance frame at ``t_us``; return the events since the previous frame.

        Inputs are assumed validated by the caller (:class:`~evla_sim.sensors.davis.Davis346`).
        The first frame after a reset only initialises the pixels and returns no events: with
        noise on, each pixel starts at a random contrast d = (log intensity) - (reference),
        uniform between its OFF and ON thresholds (the pixel's last event, signal or noise, lies
        at an unknown time in the past), and with a unit-exponential hazard to its next noise
        event (a Poisson process has no memory: that is its exact state at any time).
        """
        cfg = self.config
        if self._t_prev is None:
            self._start(frame, lux)
            self._t_prev = int(t_us)
            return empty_events()
        t0, t1 = self._t_prev, int(t_us)
        dt_s = (t1 - t0) * 1e-6
        leak = cfg.leak_rate_hz if cfg.noise else 0.0
        shot = cfg.shot_noise_hz_at_1lux if cfg.noise else 0.0
        log_intensity = self._log_intensity(frame, lux)
        flat = (self._intensity.reshape(-1), self._cutoff_hz.reshape(-1))
        filter_gain(flat[1], np.float32(-2.0 * np.pi * dt_s), self._gain)  # 1 - exp(-2 pi fc dt)
        n_active = _dvs_kernels.dvs_advance(
            flat[0],
            log_intensity.reshape(-1),
            flat[1],
            self._gain,
            dt_s,
            self._on32,
            self._off32,
            leak,
            shot,
            cfg.shot_noise_knee_hz,
            self._lp_log,
            self._lp_prev,
            self._ref,
            self._hazard,
            self._flags,
            self._active,
        )
        active = self._active[:n_active]
        key = np.uint64(_dvs_kernels.interval_key(self._noise_key, self._n_intervals))
        self._n_intervals += 1
        done, n = 0, 0
        while True:
            done, n = _dvs_kernels.dvs_emit(
                done,
                n,
                active,
                self._lp_log,
                self._lp_prev,
                self.width,
                dt_s,
                self._on32,
                self._off32,
                leak,
                shot,
                cfg.shot_noise_knee_hz,
                flat[0],
                flat[1],
                self._ref,
                self._hazard,
                self._last_t,
                t0,
                t1,
                cfg.refractory_us,
                key,
                *self._out,
            )
            if done == n_active:
                break
            self._grow_output(2 * self._out[0].size, n)  # the buffers keep their size for the next frames
        x, y, t, p = self._out
        self._t_prev = t1
        events = np.empty(n, dtype=EVENT_DTYPE)
        if t1 - t0 <= 16 * n + 65_536:
            _dvs_kernels.sort_by_time(events, x, y, t, p, n, t0, t1)
        else:  # long gap between frames: a comparison sort is cheaper than counting
            order = np.argsort(t[:n], kind="stable")
            events["x"], events["y"], events["t"], events["p"] = x[order], y[order], t[order], p[order]
        return events

    def _grow_output(self, size: int, keep: int) -> None:
        """Enlarge the event output buffers to at least ``size``, keeping their first ``keep``."""
        size = max(size, 2 * self._out[0].size, 1024)
        grown = tuple(np.empty(size, a.dtype) for a in self._out)
        for new, old in zip(grown, self._out):
            new[:keep] = old[:keep]
        self._out = grown

    def _start(self, frame: np.ndarray, lux: float) -> None:
        self._lp_log[:] = self._log_intensity(frame, lux).reshape(-1)
        self._ref[:] = self._lp_log
        if self.config.noise:
            span = self.theta_on + self.theta_off
            self._ref -= (self.rng.random((self.height, self.width)) * span - self.theta_off).reshape(-1)
            self._hazard[:] = self.rng.standard_exponential(self._hazard.size)
            self._noise_key = np.uint64(self.rng.integers(2**63))
        else:
            self._hazard.fill(0.0)
            self._noise_key = np.uint64(0)
        self._n_intervals = 0

    def _log_intensity(self, frame: np.ndarray, lux: float) -> np.ndarray:
        """Fill ``_intensity`` (lux, dark floor included) and ``_cutoff_hz``; return log intensity."""
        cfg = self.config
        _dvs_kernels.pixel_intensity(
            frame,
            float(lux),
            self.bayer,
            cfg.dark_lux,
            cfg.cutoff_hz_per_lux,
            cfg.cutoff_max_hz,
            self._intensity,
            self._cutoff_hz,
        )
        return np.log(self._intensity, out=self._log_buf)
