"""`evla-bench sensors` on a real expert episode: the phases, and the noise calibration the
paper asks of the sensor (noise takes over in the slow phases between 4 and 2 lux)."""

import numpy as np
import pytest

from evla_sim.bench.perf.expert_stream import SLOW_PHASES, record_expert_stream
from evla_sim.bench.perf.sensor_bench import SensorBenchConfig, format_episode_table, phase_rows


@pytest.fixture(scope="module")
def stream():
    return record_expert_stream("EVLA/PickPlace-v0", config=3, progress=False)


def test_the_stream_is_what_the_env_fed_its_sensor(stream):
    assert stream.success
    assert stream.renders.dtype == np.uint8 and stream.renders.shape[1:] == (260, 346, 3)
    assert stream.t_us[0] == 0 and np.all(np.diff(stream.t_us) > 0)
    assert stream.t_us[-1] == stream.step_end_us[-1]
    assert "radiance_per_dn" in stream.feed_kwargs
    assert set(SLOW_PHASES) & set(stream.phases) and {"approach", "carry"} <= set(stream.phases)
    assert stream.phase_of(np.array([1]))[0] == stream.phases[0]
    assert stream.phase_of(stream.step_end_us[-1:])[0] == stream.phases[-1]


def test_noise_takes_over_in_the_slow_phases_between_4_and_2_lux(stream):
    rows = {r["lux"]: r for r in phase_rows(stream, SensorBenchConfig(lux_levels=(200, 20, 4, 2)), progress=False)}
    slow = {lux: r["slow"]["noise_fraction"] for lux, r in rows.items()}
    assert slow[200] < slow[20] < slow[4] < slow[2]
    assert slow[200] < 0.1
    assert slow[4] < 0.5 < slow[2]  # the paper: success holds at 4 lux, drops at 2 lux
    for r in rows.values():  # the camera sees more motion, so more signal, in the fast phases
        assert r["fast"]["signal_events_per_s"] > r["slow"]["signal_events_per_s"]
        assert r["fast"]["noise_fraction"] < r["slow"]["noise_fraction"]
    text = "\n".join(
        format_episode_table(
            {
                "env_id": stream.env_id,
                "config": 3,
                "success": True,
                "renders": stream.t_us.size,
                "slow_phases": list(SLOW_PHASES),
                "rows": list(rows.values()),
            }
        )
    )
    assert "noise share" in text and f"{100 * slow[2]:.1f}%" in text
