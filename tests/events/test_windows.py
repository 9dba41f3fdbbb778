"""Event windows (paper Eq. 2 and the ablation windows) and the bounded event buffer."""

import numpy as np
import pytest

from evla_sim.events import (
    EventBuffer,
    FixedCount,
    FixedDuration,
    RecentCount,
    make_events,
    validate_events,
    window_from_spec,
)


def stream(n=20_000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.integers(0, 30, n))  # some equal timestamps
    return make_events(rng.integers(0, 346, n), rng.integers(0, 260, n), t, rng.choice([-1, 1], n))


def test_recent_count_is_the_last_n_events_up_to_t_e():
    events = stream()
    t_e = int(events["t"][12_345])
    window = RecentCount(2000).select(events, t_e)
    upto = events[events["t"] <= t_e]
    np.testing.assert_array_equal(window, upto[-2000:])


def test_recent_count_with_fewer_events_returns_them_all():
    events = stream(500)
    assert RecentCount(2000).select(events, int(events["t"][-1])).size == 500


def test_fixed_duration_is_a_half_open_time_interval():
    events = stream()
    t_e = int(events["t"][15_000])
    window = FixedDuration(20_000).select(events, t_e)
    expected = events[(events["t"] > t_e - 20_000) & (events["t"] <= t_e)]
    np.testing.assert_array_equal(window, expected)


def test_fixed_count_is_the_last_complete_slice():
    events = stream()
    t_e = int(events["t"][4_500])
    stop = np.searchsorted(events["t"], t_e, side="right")
    window = FixedCount(1000).select(events, t_e)
    start = (stop // 1000 - 1) * 1000
    np.testing.assert_array_equal(window, events[start : start + 1000])


@pytest.mark.parametrize("window", [RecentCount(2000), FixedCount(500), FixedDuration(40_000)])
def test_buffer_gives_the_same_windows_as_the_whole_stream_with_bounded_memory(window):
    events = stream(60_000)
    buffer = EventBuffer([window])
    sizes = []
    seen = 0
    for chunk in np.array_split(events, 300):
        buffer.append(chunk)
        seen += chunk.size
        t_e = int(chunk["t"][-1])
        np.testing.assert_array_equal(buffer.select(window, t_e), window.select(events[:seen], t_e))
        sizes.append(buffer._data.size)
    assert max(sizes) == sizes[len(sizes) // 4]  # storage stopped growing early
    assert max(sizes) < 20_000


def test_buffer_reset_forgets_everything():
    buffer = EventBuffer([RecentCount(10)])
    buffer.append(stream(100))
    buffer.reset()
    assert len(buffer) == 0 and buffer.select(RecentCount(10), 10**9).size == 0


def test_buffer_rejects_out_of_order_appends_and_unknown_windows():
    buffer = EventBuffer([RecentCount(10)])
    events = stream(100)
    buffer.append(events[50:])
    with pytest.raises(ValueError, match="before the buffer's newest"):
        buffer.append(events[:10])
    with pytest.raises(ValueError, match="not one this buffer was sized for"):
        buffer.select(RecentCount(11), 0)


def test_buffer_refuses_a_window_it_may_have_dropped():
    buffer = EventBuffer([RecentCount(100)])
    events = stream(5_000)
    buffer.append(events)
    with pytest.raises(ValueError, match="already dropped"):
        buffer.select(RecentCount(100), int(events["t"][1000]))


@pytest.mark.parametrize("bad", [0, -5, 2.5, True, "10"])
def test_window_sizes_must_be_positive_integers(bad):
    for cls in (RecentCount, FixedCount, FixedDuration):
        with pytest.raises(ValueError, match=repr(bad).replace("(", r"\(")):
            cls(bad)


def test_window_from_spec():
    assert window_from_spec("recent_count", 2000) == RecentCount(2000)
    assert window_from_spec("fixed_duration", 5000) == FixedDuration(5000)
    with pytest.raises(ValueError, match="'sliding'"):
        window_from_spec("sliding", 10)


def test_validate_events_names_the_problem():
    events = stream(10)
    back = events.copy()
    back["t"][5] = back["t"][4] - 1
    with pytest.raises(ValueError, match="backwards at index 5"):
        validate_events(back)
    bad_p = events.copy()
    bad_p["p"][3] = 0
    with pytest.raises(ValueError, match="event 3 has polarity 0"):
        validate_events(bad_p)
    with pytest.raises(ValueError, match="x=400"):
        validate_events(make_events([400], [0], [0], [1]), width=346, height=260)
    with pytest.raises(ValueError, match="dtype"):
        validate_events(np.zeros(3))
