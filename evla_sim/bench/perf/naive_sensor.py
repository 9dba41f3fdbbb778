"""Naive reference implementations the sensor benchmark measures the real ones against.

These are the textbook vectorised-numpy versions (as one would first write them): useful as
speed references and, with noise and filtering off, as an independent check of the event
timing and counts. They are not used by the simulator.
"""

from __future__ import annotations

import numpy as np

from evla_sim.events.types import EVENT_DTYPE, empty_events

_LUMA = np.array([0.2126, 0.7152, 0.0722])


class NaiveDvs:
    """Log-intensity change events in plain numpy: per-pixel thresholds, several events per
    large change at linearly interpolated times, optional shot noise drawn with one Poisson draw
    per pixel, and a final argsort. No photoreceptor low-pass and no refractory period (neither
    vectorises)."""

    def __init__(self, theta_on, theta_off, rng: np.random.Generator, shot_hz_at_1lux=0.0, dark_lux=0.05):
        self.theta_on, self.theta_off = np.asarray(theta_on, float), np.asarray(theta_off, float)
        self.rng = rng
        self.shot_hz_at_1lux = shot_hz_at_1lux
        self.dark_lux = dark_lux
        self.ref = self.prev = None
        self.t_prev = None

    def step(self, frame: np.ndarray, t_us: int, lux: float) -> np.ndarray:
        intensity = lux * (frame @ _LUMA) + self.dark_lux
        log_i = np.log(intensity)
        if self.ref is None:
            self.ref, self.prev, self.t_prev = log_i.copy(), log_i, t_us
            return empty_events()
        t0, span = self.t_prev, t_us - self.t_prev
        d = log_i - self.ref
        n_on = np.where(d >= self.theta_on, np.floor(d / self.theta_on), 0).astype(np.int64)
        n_off = np.where(d <= -self.theta_off, np.floor(-d / self.theta_off), 0).astype(np.int64)
        n = (n_on + n_off).ravel()
        pix = np.repeat(np.arange(n.size), n)
        k = np.arange(pix.size) - np.repeat(np.cumsum(n) - n, n) + 1
        on = n_on.ravel()[pix] > 0
        step = np.where(on, self.theta_on.ravel()[pix], -self.theta_off.ravel()[pix])
        old = self.prev.ravel()[pix]
        slope = log_i.ravel()[pix] - old
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(slope != 0, (self.ref.ravel()[pix] + k * step - old) / slope, 1.0)
        t = t0 + np.floor(np.clip(frac, 0, 1) * span + 0.5).astype(np.int64)
        t = np.maximum(t, t0 + 1)
        p = np.where(on, 1, -1)
        if self.shot_hz_at_1lux > 0:
            counts = self.rng.poisson(self.shot_hz_at_1lux / intensity.ravel() * span * 1e-6)
            noise_pix = np.repeat(np.arange(counts.size), counts)
            noise_t = t0 + 1 + self.rng.integers(0, span, noise_pix.size)
            noise_p = self.rng.choice(np.array([-1, 1]), noise_pix.size)
            pix, t, p = (np.concatenate(a) for a in ((pix, noise_pix), (t, noise_t), (p, noise_p)))
        order = np.argsort(t, kind="stable")
        _h, w = log_i.shape
        events = np.empty(order.size, EVENT_DTYPE)
        events["x"], events["y"] = pix[order] % w, pix[order] // w
        events["t"], events["p"] = t[order], p[order]
        self.ref = self.ref + (n_on - n_off) * np.where(n_on > 0, self.theta_on, self.theta_off)
        self.prev, self.t_prev = log_i, t_us
        return events


def naive_aps_frame(frames, weights, lux, config, rng: np.random.Generator) -> np.ndarray:
    """One APS frame the straightforward way: weighted mean of the radiance frames in the
    exposure, float64 electrons, ``rng.poisson`` shot noise, ``rng.normal`` read noise."""
    mean_radiance = np.tensordot(np.asarray(weights, float), np.asarray(frames, float), axes=1)
    mean_e = mean_radiance * lux * config.exposure_s * config.electrons_per_lux_s
    mean_e += config.dark_current_e_per_s * config.exposure_s
    electrons = rng.poisson(mean_e) + rng.normal(0.0, config.read_noise_e, mean_e.shape)
    electrons = np.clip(electrons, 0, config.full_well_e)
    dn = np.minimum(np.round(electrons * config.conversion_gain_dn_per_e), config.adc_max_dn)
    out = np.maximum(dn - config.black_level_dn, 0) * (255.0 / (config.adc_max_dn - config.black_level_dn))
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def naive_count_frame(events: np.ndarray, height: int, width: int) -> np.ndarray:
    """Paper Eq. 3 with ``np.add.at`` and float64 arithmetic."""
    counts = np.zeros((height, width))
    np.add.at(counts, (events["y"].astype(int), events["x"].astype(int)), 1.0)
    span = counts.max() - counts.min()
    norm = (counts - counts.min()) / span if span > 0 else np.zeros_like(counts)
    return np.stack([norm, norm, norm], axis=-1)
