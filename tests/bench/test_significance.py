"""The paired comparisons of the paper's claims: matched episodes only, failed episodes as 0,
the exact sign-flip p, one row per lux level."""

import pytest

from evla_sim.bench.paper.significance import paired_comparison, to_markdown


def record(policy, lux, config, score, status="ok", seed=0):
    job = {"task": "EVLA/PickPlace-v0", "condition": {"label": f"{lux:g} lux", "lux": float(lux)},
           "variant": {"label": "", "event_frame": {}}, "policy": policy, "config": config, "seed": seed}  # fmt: skip
    out = {"job": job, "status": status}
    if status == "ok":
        out.update(score=score, is_success=score == 1.0)
    return out


def test_a_policy_that_wins_every_matched_episode_is_significant():
    records = [record("adapter", 20, c, 1.0) for c in range(10)] + [record("image_only", 20, c, 0.0) for c in range(10)]
    records.append(record("adapter", 20, 99, 0.0))  # no partner: not compared
    (row,) = paired_comparison({"records": records}, "adapter", "image_only")
    assert row["n"] == 10 and row["successes"] == 10 and row["baseline_successes"] == 0
    assert row["difference_points"] == 100.0 and row["ci95_points"] == [100.0, 100.0]
    assert row["p"] == pytest.approx(2 / 2**10) and row["test"] == "exact"
    assert "**0.00195**" in to_markdown({"lowlight": [row]})


def test_failed_episodes_score_zero_and_equal_policies_give_p_one():
    records = [record("a", 75, 0, 0.5), record("b", 75, 0, 0.0, status="failed")]
    records += [record("a", 20, c, 0.5) for c in range(3)] + [record("b", 20, c, 0.5) for c in range(3)]
    rows = paired_comparison({"records": records}, "a", "b")
    assert [r["level"] for r in rows] == [75.0, 20.0] and rows[0]["unit"] == "lux"  # brightest first
    assert rows[0]["difference_points"] == 50.0
    assert rows[1]["difference_points"] == 0.0 and rows[1]["p"] == 1.0
    assert paired_comparison({"records": records}, "a", "nobody") == []


def test_exposure_levels_are_compared_mildest_first():
    """Tab. 3 (unit ms): rows from the shortest exposure, keyed by exposure, not by the lux the
    blur preset lowers with it."""

    def blurred(policy, ms, score):
        out = record(policy, 2000.0 / ms, 0, score)
        out["job"]["condition"].update(label=f"{ms:g} ms", exposure_s=ms / 1000.0)
        return out

    records = [blurred("adapter", ms, 1.0) for ms in (1000, 100)] + [
        blurred("image_only", ms, 0.0) for ms in (100, 1000)
    ]
    rows = paired_comparison({"records": records}, "adapter", "image_only", unit="ms")
    assert [(r["level"], r["unit"]) for r in rows] == [(100.0, "ms"), (1000.0, "ms")]
    assert "| 100 ms |" in to_markdown({"blur": rows})


def varied(policy, lux, config, score, variant):
    out = record(policy, lux, config, score)
    out["job"]["variant"]["label"] = variant
    return out


def test_each_variant_is_compared_on_its_own_and_the_survival_summary_names_where_it_fails():
    """A table of sensor variants: one row per (variant, level), never episodes of two variants
    pooled; the summary counts the variants under which the default row's sign holds at p < 0.05."""
    from evla_sim.bench.paper.significance import survival

    records = []
    for c in range(10):
        records += [varied("adapter", 20, c, 1.0, "a"), varied("image_only", 20, c, 0.0, "a")]
        records += [varied("adapter", 20, c, 0.5 if c < 2 else 0.0, "b"), varied("image_only", 20, c, 0.0, "b")]
    rows = paired_comparison({"records": records}, "adapter", "image_only")
    assert [(r["variant"], r["n"], r["successes"]) for r in rows] == [("a", 10, 10), ("b", 10, 0)]
    default = {**rows[0], "variant": "default (from lowlight)"}
    (summary,) = survival([default, *rows])
    assert summary["holds_under"] == ["a"] and summary["fails_under"] == ["b"]
    text = to_markdown({"sensitivity": [default, *rows]})
    assert "| `adapter` | `image_only` | b | 20 lux | 0 / 0 (of 10) |" in text
    assert "it does not hold under b (1 of 2)" in text


def test_a_table_with_a_mean_column_also_compares_all_levels_at_once():
    """Tab. 4: per level, then one row on every level's matched episodes (paired on the level
    too), whose difference is the difference of the two means."""
    records = []
    for lux, wins in ((75, 10), (20, 4)):
        records += [record("adapter_window500", lux, c, 1.0 if c < wins else 0.0) for c in range(10)]
        records += [record("adapter", lux, c, 1.0 if c < 5 else 0.0) for c in range(10)]
    rows = paired_comparison({"records": records}, "adapter_window500", "adapter", pooled=True)
    assert [(r["level"], r["n"], r["successes"]) for r in rows] == [(75.0, 10, 10), (20.0, 10, 4), (None, 20, 14)]
    assert rows[-1]["levels"] == 2 and rows[-1]["baseline_successes"] == 10
    assert rows[-1]["difference_points"] == pytest.approx((50.0 - 10.0) / 2)
    assert "| all 2 levels | 14 / 10 (of 20) | +20.0 |" in to_markdown({"windows": rows})
    assert [r["level"] for r in paired_comparison({"records": records}, "adapter_window500", "adapter")] == [75, 20]


def test_tab4_compares_each_window_adapter_with_the_lowlight_sweeps_2000_event_adapter(tmp_path):
    import json

    from evla_sim.bench.paper.significance import compare

    own = [record(f"adapter_window{w}", 20, c, 1.0) for w in ("500", "4000", "20ms") for c in range(10)]
    (tmp_path / "windows").mkdir()
    (tmp_path / "windows" / "results.json").write_text(json.dumps({"records": own}))
    lowlight = [record("adapter", 20, c, 0.0) for c in range(10)] + [
        record("image_only", 20, c, 0.0) for c in range(10)
    ]
    (tmp_path / "lowlight").mkdir()
    (tmp_path / "lowlight" / "results.json").write_text(json.dumps({"records": lowlight}))
    rows = compare(tmp_path)["windows"]
    assert {(r["policy"], r["baseline"]) for r in rows} == {
        (f"adapter_window{w}", "adapter") for w in ("500", "4000", "20ms")
    }
    assert all(r["n"] == 10 and r["difference_points"] == 100.0 for r in rows)  # one level: no pooled row
    assert "windows" not in compare(tmp_path, stale=frozenset({"windows"}))  # the earlier policies' episodes
    assert "windows" not in compare(tmp_path, stale=frozenset({"lowlight"}))  # its 2000-event row is stale


def test_the_sensitivity_table_takes_its_default_rows_from_lowlight_at_its_own_levels(tmp_path):
    import json

    from evla_sim.bench.paper.significance import compare

    own = [varied(p, 20, c, 1.0 if p == "adapter" else 0.0, "DVS threshold x0.8") for p in ("adapter", "image_only") for c in range(4)]  # fmt: skip
    lowlight = [record(p, lux, c, 0.5) for p in ("adapter", "image_only") for lux in (75, 20) for c in range(4)]
    for name, records in (("sensitivity", own), ("lowlight", lowlight)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"records": records}))
    rows = compare(tmp_path)["sensitivity"]
    assert [(r["variant"], r["level"]) for r in rows] == [
        ("default (from lowlight)", 20.0),
        ("DVS threshold x0.8", 20.0),
    ]
    assert rows[0]["difference_points"] == 0.0 and rows[1]["difference_points"] == 100.0  # 75 lux: not this table's
