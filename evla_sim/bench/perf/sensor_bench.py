"""``evla-bench sensors``: calibration, event rates and speed of the simulated DAVIS346.

A synthetic mid-grey texture slides across the 346x260 sensor at each lux level, slowly enough
(3 px/s, rendered at 125 Hz for 1 s) that its signal event rate (~1e5 events/s) resembles the
wrist camera's during the scripted Pick-Place expert. Reported per lux:

- ``aps``: mean grey level (0-255), fraction of pixels below 20 and equal to 0 of the frames
  (10 ms exposure, 30 FPS);
- ``dvs``: signal event rate (moving scene, noise off) and noise event rate (the same scene held
  still, noise on), events per second over the whole sensor;
- ``episode``: the scripted expert's Pick-Place episode on fixed configuration 3, rendered once
  (:mod:`evla_sim.bench.perf.expert_stream`) and fed to a fresh camera at each lux: signal event rate
  and noise share of the events in its slow phases (grasp and placing) and in its fast ones
  (:func:`phase_rows`).

``speed`` (one thread, medians over repeats; the texture moving at 45 px/s rendered at 240 Hz,
about 7k events per frame pair): the DVS per frame pair (noise on, 20 lux), the APS
per frame (exposure integration + readout; at 200 lux, where every pixel gets noise, and at
20 lux, where black-clipped pixels skip the noise arithmetic), the count representation of a 2000-event
recent-count window, each with the naive numpy reference of :mod:`evla_sim.bench.perf.naive_sensor`
and the ratio naive / evla-sim (how many times faster).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from evla_sim.bench.perf.expert_stream import SLOW_PHASES, WristStream, record_expert_stream
from evla_sim.bench.perf.naive_sensor import NaiveDvs, naive_aps_frame, naive_count_frame
from evla_sim.events import EventBuffer, RecentCount, count_frame
from evla_sim.provenance import run_context
from evla_sim.sensors import ApsConfig, Davis346, Davis346Config, DvsConfig
from evla_sim.sensors.aps import readout
from evla_sim.sensors.synthetic import MovingTexture

LUX_LEVELS = (200, 100, 75, 40, 20, 10, 4, 2)


@dataclass(frozen=True)
class SensorBenchConfig:
    """What ``evla-bench sensors`` runs: lux levels, stream length, speed repeats, scene."""

    lux_levels: tuple[float, ...] = LUX_LEVELS
    duration_s: float = 1.0
    calibration_render_rate_hz: float = 125.0
    calibration_velocity_px_per_s: tuple[float, float] = (3.0, 1.0)
    render_rate_hz: float = 240.0
    speed_repeats: int = 60
    velocity_px_per_s: tuple[float, float] = (45.0, 15.0)
    episode_env_id: str = "EVLA/PickPlace-v0"
    episode_config: int = 3
    seed: int = 0

    def __post_init__(self):
        if not self.lux_levels or any(not (np.isfinite(lx) and lx >= 0) for lx in self.lux_levels):
            raise ValueError(f"lux_levels must be non-empty, finite and >= 0; got {self.lux_levels!r}")
        for name in ("duration_s", "render_rate_hz", "calibration_render_rate_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0; got {getattr(self, name)!r}")
        if self.speed_repeats < 3:
            raise ValueError(f"speed_repeats must be >= 3; got {self.speed_repeats!r}")


def _times_us(duration_s: float, rate_hz: float) -> np.ndarray:
    return np.round(np.arange(0, duration_s * 1e6 + 1, 1e6 / rate_hz)).astype(np.int64)


def _median_ms(samples: list[float]) -> float:
    return float(np.median(samples) * 1e3)


def calibration_rows(cfg: SensorBenchConfig, progress: bool = True) -> tuple[list[dict], list[dict]]:
    t = _times_us(cfg.duration_s, cfg.calibration_render_rate_hz)
    moving = MovingTexture(velocity_px_per_s=cfg.calibration_velocity_px_per_s, seed=cfg.seed).frames(t)
    still = np.repeat(moving[:1], t.size, axis=0)
    aps_rows, dvs_rows = [], []
    for lux in tqdm(cfg.lux_levels, desc="lux levels", disable=not progress):
        rng = np.random.default_rng(cfg.seed)
        reading = Davis346(Davis346Config(), rng).feed(moving, t, lux)
        images = np.stack([f.image for f in reading.frames])
        aps_rows.append(
            {
                "lux": lux,
                "exposure_s": ApsConfig().exposure_s,
                "mean_255": round(float(images.mean()), 2),
                "frac_below_20": round(float((images < 20).mean()), 4),
                "frac_zero": round(float((images == 0).mean()), 4),
            }
        )
        quiet = Davis346(Davis346Config(dvs=DvsConfig(noise=False)), np.random.default_rng(cfg.seed))
        signal = quiet.feed(moving, t, lux).events.size
        noise = Davis346(Davis346Config(), np.random.default_rng(cfg.seed)).feed(still, t, lux).events.size
        duration = (t[-1] - t[0]) * 1e-6
        dvs_rows.append(
            {
                "lux": lux,
                "signal_events_per_s": round(signal / duration),
                "noise_events_per_s": round(noise / duration),
                "noise_to_signal": round(noise / max(signal, 1), 4),
            }
        )
    return aps_rows, dvs_rows


def noise_sources_off(dvs: DvsConfig) -> DvsConfig:
    """``dvs`` without shot noise and leak but otherwise the same: with ``noise=True`` its pixels
    still start at random contrasts (drawn as with noise), so the events it gives are the
    signal of a camera whose noise sources are on, from the same seed."""
    return dataclasses.replace(dvs, shot_noise_hz_at_1lux=0.0, leak_rate_hz=0.0)


def _phase_events(stream: WristStream, lux: float, dvs, seed: int) -> dict[str, int]:
    """Events the stream gives a fresh camera at ``lux``, counted per phase group."""
    camera = Davis346(dataclasses.replace(stream.sensor_config, dvs=dvs), np.random.default_rng(seed))
    counts = {"slow": 0, "fast": 0}
    for render, t in zip(stream.renders, stream.t_us):
        events = camera.feed(render, int(t), lux, **stream.feed_kwargs).events
        if events.size:
            slow = np.isin(stream.phase_of(events["t"]), SLOW_PHASES)
            counts["slow"] += int(slow.sum())
            counts["fast"] += int(events.size - slow.sum())
    return counts


def phase_rows(
    stream: WristStream, cfg: SensorBenchConfig, progress: bool = True, dvs: DvsConfig | None = None
) -> list[dict]:
    """Signal and noise event rates (events/s over the whole sensor) in the expert's slow and
    fast phases, per lux: signal = the stream with the noise sources off
    (:func:`noise_sources_off`), total = with them on, from the same pixel states; the noise
    fraction is (total - signal) / total, the share of events that carry no scene change.
    ``dvs``: the DVS settings to measure (default: the env's)."""
    dvs = dvs if dvs is not None else stream.sensor_config.dvs
    fast_phases = sorted(set(stream.phases) - set(SLOW_PHASES))
    durations = {"slow": stream.duration_s(SLOW_PHASES), "fast": stream.duration_s(fast_phases)}
    rows = []
    for lux in tqdm(cfg.lux_levels, desc="lux levels (expert episode)", disable=not progress):
        signal = _phase_events(stream, lux, noise_sources_off(dvs), cfg.seed)
        total = _phase_events(stream, lux, dvs, cfg.seed)
        row = {"lux": lux}
        for group in ("slow", "fast"):
            seconds = max(durations[group], 1e-9)
            row[group] = {
                "duration_s": round(durations[group], 3),
                "signal_events_per_s": round(signal[group] / seconds),
                "total_events_per_s": round(total[group] / seconds),
                "noise_fraction": round((total[group] - signal[group]) / max(total[group], 1), 4),
            }
        rows.append(row)
    return rows


def speed_figures(cfg: SensorBenchConfig) -> dict:
    lux = 20.0
    n = cfg.speed_repeats
    t = _times_us((n + 1) / cfg.render_rate_hz, cfg.render_rate_hz)
    frames = MovingTexture(velocity_px_per_s=cfg.velocity_px_per_s, seed=cfg.seed).frames(t)
    camera = Davis346(Davis346Config(), np.random.default_rng(cfg.seed))
    dvs = camera.dvs

    def time_dvs(step) -> tuple[float, float]:
        step(frames[0], int(t[0]), lux)
        samples, counts = [], []
        for i in range(1, len(t)):
            start = time.perf_counter()
            events = step(frames[i], int(t[i]), lux)
            samples.append(time.perf_counter() - start)
            counts.append(events.size)
        return _median_ms(samples), float(np.median(counts))

    dvs.reset()
    dvs_ms, dvs_events = time_dvs(dvs.step)
    naive = NaiveDvs(
        *camera.thresholds,
        np.random.default_rng(cfg.seed),
        shot_hz_at_1lux=DvsConfig().shot_noise_hz_at_1lux,
        dark_lux=DvsConfig().dark_lux,
    )
    naive_ms, naive_events = time_dvs(naive.step)

    # APS: all integration work of one frame's window plus its readout, per frame; at 200 lux
    # (every pixel draws noise) and at 20 lux (black-clipped pixels skip the draw)
    def time_aps(aps_lux: float) -> float:
        integrator = camera.exposure
        integrator.reset()
        samples, pending = [], 0.0
        for i in range(len(t)):
            start = time.perf_counter()
            closed = integrator.push(frames[i], int(t[i]), aps_lux)
            for s, e, at_end, at_start in closed:
                readout(
                    at_end, at_start, (e - s) * 1e-6, camera.config.aps, camera.fixed_pattern, camera._aps_rng, False
                )
            pending += time.perf_counter() - start
            if closed:
                samples.append(pending)
                pending = 0.0
        return _median_ms(samples[1:])  # frame 0 is the held first render

    aps_ms = time_aps(200.0)
    aps_ms_dim = time_aps(lux)
    aps_cfg = camera.config.aps
    in_window = [i for i in range(len(t)) if 23_333 <= t[i] <= 33_333]
    weights = np.full(len(in_window), 1.0 / len(in_window))
    naive_rng = np.random.default_rng(cfg.seed)
    naive_aps = []
    for _ in range(max(5, n // 6)):
        start = time.perf_counter()
        naive_aps_frame(frames[in_window], weights, 200.0, aps_cfg, naive_rng)
        naive_aps.append(time.perf_counter() - start)
    naive_aps_ms = _median_ms(naive_aps)

    # count representation of a 2000-event recent-count window
    camera.reset(np.random.default_rng(cfg.seed))
    stream = camera.feed(frames, t, lux).events
    window = RecentCount(2000)
    buffer = EventBuffer([window])
    buffer.append(stream)
    t_e = int(stream["t"][-1])
    ours, theirs = [], []
    for _ in range(n):
        start = time.perf_counter()
        count_frame(buffer.select(window, t_e), 260, 346)
        ours.append(time.perf_counter() - start)
        start = time.perf_counter()
        naive_count_frame(window.select(stream, t_e), 260, 346)
        theirs.append(time.perf_counter() - start)
    count_ms, naive_count_ms = _median_ms(ours), _median_ms(theirs)

    return {
        "lux": lux,
        "render_rate_hz": cfg.render_rate_hz,
        "dvs_ms_per_pair": round(dvs_ms, 3),
        "dvs_events_per_pair": dvs_events,
        "aps_ms_per_frame": round(aps_ms, 3),
        "aps_lux": 200.0,
        "aps_ms_per_frame_at_20_lux": round(aps_ms_dim, 3),
        "count_window_ms": round(count_ms, 4),
        "naive": {
            "dvs_ms_per_pair": round(naive_ms, 3),
            "dvs_events_per_pair": naive_events,
            "aps_ms_per_frame": round(naive_aps_ms, 3),
            "count_window_ms": round(naive_count_ms, 4),
        },
        "speedup_vs_naive": {
            "dvs": round(naive_ms / dvs_ms, 2),
            "aps": round(naive_aps_ms / aps_ms, 2),
            "count_window": round(naive_count_ms / count_ms, 2),
        },
        "targets_ms": {"dvs_ms_per_pair": 0.8, "aps_ms_per_frame": 2.0, "count_window_ms": 0.2},
    }


def _warm_up() -> None:
    """Compile (or load from cache) the numba kernels outside the timed region."""
    t = np.array([0, 4167, 8333, 33333])
    frames = MovingTexture(height=32, width=32).frames(t)
    for bayer in (False, True):
        Davis346(Davis346Config(width=32, height=32, bayer=bayer), np.random.default_rng(0)).feed(frames, t, 20)


def run(cfg: SensorBenchConfig, progress: bool = True) -> dict:
    """Run the whole sensor benchmark and return its JSON-ready result."""
    _warm_up()
    aps_rows, dvs_rows = calibration_rows(cfg, progress)
    stream = record_expert_stream(cfg.episode_env_id, cfg.episode_config, seed=cfg.seed, progress=progress)
    episode = {
        "env_id": stream.env_id,
        "config": stream.config,
        "success": stream.success,
        "renders": int(stream.t_us.size),
        "slow_phases": list(SLOW_PHASES),
        "rows": phase_rows(stream, cfg, progress),
    }
    del stream
    return {
        "benchmark": "sensors",
        "config": dataclasses.asdict(cfg),
        "sensor": dataclasses.asdict(Davis346Config()),
        "context": run_context(),
        "aps": aps_rows,
        "dvs": dvs_rows,
        "episode": episode,
        "speed": speed_figures(cfg),
    }


def format_episode_table(episode: dict) -> list[str]:
    """The per-phase event rates of the scripted expert's episode, as lines."""
    rows = episode["rows"]
    slow_s, fast_s = rows[0]["slow"]["duration_s"], rows[0]["fast"]["duration_s"]
    outcome = "success" if episode["success"] else "FAILED"
    lines = [
        f"scripted expert, {episode['env_id']} fixed configuration {episode['config']} ({outcome})",
        f"slow phases {slow_s:.1f} s ({', '.join(episode['slow_phases'])}); the others, fast, {fast_s:.1f} s",
        f"{'':>6} {'slow: signal ev/s':>18} {'noise share':>12} {'fast: signal ev/s':>18} {'noise share':>12}",
    ]
    for r in rows:
        lines.append(
            f"{r['lux']:>6g} {r['slow']['signal_events_per_s']:>18,} {r['slow']['noise_fraction']:>12.1%} "
            f"{r['fast']['signal_events_per_s']:>18,} {r['fast']['noise_fraction']:>12.1%}"
        )
    lines.append(
        "(signal: shot noise and leak off, same pixel states; noise share: (events with them - signal) / events with them)"
    )
    return lines


def format_table(result: dict) -> str:
    """The human-readable summary printed by ``evla-bench sensors``."""
    v = result["config"]["calibration_velocity_px_per_s"]
    lines = [
        f"DAVIS346 model, 346x260, 10 ms exposure, synthetic mid-grey texture moving at {v[0]:g}, {v[1]:g} px/s",
        "",
    ]
    lines.append(
        f"{'lux':>6} {'mean/255':>9} {'<20':>7} {'==0':>7} {'signal ev/s':>12} {'noise ev/s':>11} {'noise/signal':>13}"
    )
    for a, d in zip(result["aps"], result["dvs"]):
        lines.append(
            f"{a['lux']:>6g} {a['mean_255']:>9.1f} {a['frac_below_20']:>7.1%} {a['frac_zero']:>7.1%} "
            f"{d['signal_events_per_s']:>12,} {d['noise_events_per_s']:>11,} {d['noise_to_signal']:>13.2f}"
        )
    lines += ["", "(noise ev/s: the texture held still, noise on)"]
    if "episode" in result:
        lines += ["", *format_episode_table(result["episode"])]
    s = result["speed"]
    lines += ["", f"speed, one thread ({s['lux']:g} lux, noise on); target; naive numpy reference; naive / evla-sim"]
    rows = [
        ("DVS ms per frame pair", "dvs_ms_per_pair", "dvs"),
        ("APS ms per frame", "aps_ms_per_frame", "aps"),
        ("count window ms (2000 ev)", "count_window_ms", "count_window"),
    ]
    for label, key, ratio in rows:
        lines.append(
            f"  {label:<27} {s[key]:>8.3f}   <= {s['targets_ms'][key]:<5g} {s['naive'][key]:>8.3f}   x{s['speedup_vs_naive'][ratio]:.1f}"
        )
    lines.append(f"  APS ms per frame at 20 lux: {s['aps_ms_per_frame_at_20_lux']:.3f} (APS row above: 200 lux)")
    lines.append(
        f"  events per pair: {s['dvs_events_per_pair']:.0f} (naive reference: {s['naive']['dvs_events_per_pair']:.0f})"
    )
    return "\n".join(lines)
