"""evla-bench compare: the regression gate. Exact p-values against hand computations, verdicts and
exit codes on small synthetic results, clear input errors, the Markdown table, and one real run
compared against itself."""

import json
import re
from pathlib import Path

import pytest

from evla_sim.bench.cli import main
from evla_sim.bench.sweeps import report
from evla_sim.bench.sweeps.presets import Condition, Preset
from evla_sim.bench.sweeps.run_sweep import run_sweep
from evla_sim.bench.sweeps.stats import MONTE_CARLO_RESAMPLES, permutation_test, sign_flip_test

TASK = "EVLA/PickPlace-v0"
REPO = Path(__file__).resolve().parents[2]


def record(score=1.0, config=0, seed=0, condition="200 lux", policy="scripted_expert", variant="", task=TASK):
    """A results row with the fields of :func:`evla_sim.bench.sweeps.sweep.run_job`; ``score=None``: a failed episode."""
    lux = float(condition.split()[0])
    job = {
        "task": task,
        "condition": {"label": condition, "lux": lux, "exposure_s": 0.01},
        "policy": policy,
        "variant": {"label": variant, "event_frame": {}},
        "config": config,
        "seed": seed,
        "env_kwargs": {},
    }
    where = f"config={config}" if config is not None else "random"
    key = f"{task}|{condition}|{policy}|{variant}|{where}|seed={seed}"
    if score is None:
        return {"key": key, "status": "failed", "job": job, "error": "RuntimeError: boom", "attempts": 2}
    return {"key": key, "status": "ok", "job": job, "score": score, "is_success": score == 1.0, "stages": {}}


def write_run(path: Path, records) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    result = {"benchmark": "run", "preset": "tiny", "policies": {}, "records": records, "tables": {}, "context": {}}
    (path / "results.json").write_text(json.dumps(result))
    return path


def scores(values, **kwargs):
    """One record per fixed configuration 0..n-1 with these scores."""
    return [record(v, config=c, **kwargs) for c, v in enumerate(values)]


def compare(tmp_path, new_records, base_records, *options):
    """Run the CLI on two synthetic runs; returns (exit code, the JSON comparison)."""
    new = write_run(tmp_path / "new", new_records)
    base = write_run(tmp_path / "base", base_records)
    out = tmp_path / "compare.json"
    code = main(["compare", str(new), str(base), "--json", str(out), *options])
    return code, json.loads(out.read_text())


def cell(result, condition="200 lux"):
    (row,) = [r for r in result["cells"] if r["condition"] == condition]
    return row


# ---------------------------------------------------------------- the tests themselves, by hand


def test_sign_flip_exact_p_matches_hand_computation():
    # all 10 differences negative: only the all-minus and all-plus patterns reach |sum| = 10
    assert sign_flip_test([-1.0] * 10) == (2 / 1024, "exact")
    assert sign_flip_test([-1.0] * 10 + [0.0] * 5) == (2 / 1024, "exact")  # zeros flip to themselves
    # sums 0.5 * (sum of 4 signs): |sum| >= 1 unless the signs cancel (6 of 16 patterns)
    assert sign_flip_test([0.5, 0.5, 0.5, -0.5]) == (10 / 16, "exact")
    # |sum| = 4.9: the five -1 must share a sign (2 ways), 0.1 either (2 ways; 4.9 itself is a tie, counted)
    assert sign_flip_test([-1, -1, -1, -1, -1, 0.1])[0] == pytest.approx(4 / 64)
    assert sign_flip_test([-1.0]) == (1.0, "exact")  # one change is never evidence
    assert sign_flip_test([0.0] * 10) == (1.0, "exact")  # identical scores
    assert sign_flip_test([]) == (1.0, "exact")


def test_sign_flip_monte_carlo_is_seeded_and_stated():
    p, how = sign_flip_test([-1.0] * 20)  # 20 non-zero differences: beyond exact enumeration
    assert how == "Monte-Carlo"
    assert p == sign_flip_test([-1.0] * 20)[0]  # fixed seed: the same p every run
    # exact p is 2 / 2^20: essentially no resample reaches it, so p = (hits + 1) / (R + 1)
    assert 1 / (MONTE_CARLO_RESAMPLES + 1) <= p <= 3 / (MONTE_CARLO_RESAMPLES + 1)
    # a balanced mixture is nowhere near significant
    assert sign_flip_test([1.0, -1.0] * 10)[0] > 0.9


def test_unpaired_permutation_exact_p_matches_hand_computation():
    # 4 values split 2/2 in C(4, 2) = 6 ways; |mean difference| = 1 only for {1, 1} vs {0, 0} and back
    assert permutation_test([1.0, 1.0], [0.0, 0.0]) == (pytest.approx(2 / 6), "exact")
    assert permutation_test([0.0] * 4, [1.0] * 4) == (pytest.approx(2 / 70), "exact")
    assert permutation_test([0.5] * 3, [0.5] * 5) == (1.0, "exact")
    p, how = permutation_test([0.0] * 10, [1.0] * 10)  # C(20, 10) = 184756 splits: Monte-Carlo
    assert how == "Monte-Carlo" and p < 0.001 and p == permutation_test([0.0] * 10, [1.0] * 10)[0]


# ---------------------------------------------------------------- verdicts and exit codes


def test_a_collapse_on_ten_configurations_regresses(tmp_path, capsys):
    code, result = compare(tmp_path, scores([0.0] * 10), scores([1.0] * 10))
    assert code == 1
    row = cell(result)
    assert row["verdict"] == "regressed" and row["p"] == 2 / 1024 and row["difference_points"] == -100.0
    assert row["baseline"] == {"mean_points": 100.0, "n": 10, "failed": 0}
    assert row["new"]["mean_points"] == 0.0 and row["pairs"] == 10
    assert row["test"] == "paired sign-flip, exact"
    out = capsys.readouterr().out
    assert "regressed" in out and "0.00195" in out and "-100.0" in out and "FAIL" in out
    assert "fails the gate: EVLA/PickPlace-v0 | scripted_expert | - | 200 lux: regressed" in out


def test_one_episode_halving_is_no_evidence(tmp_path):
    code, result = compare(tmp_path, scores([0.5] + [1.0] * 9), scores([1.0] * 10))
    row = cell(result)
    assert code == 0 and row["verdict"] == "no evidence"
    assert row["difference_points"] == pytest.approx(-5.0) and row["p"] == 1.0


def test_a_consistent_drop_below_the_threshold_is_no_regression(tmp_path):
    new, base = scores([0.95] * 10), scores([1.0] * 10)
    code, result = compare(tmp_path, new, base)  # significant (p = 2/1024) but only -5 points
    assert code == 0 and cell(result)["verdict"] == "no evidence" and cell(result)["p"] == 2 / 1024
    code, result = compare(tmp_path, new, base, "--threshold", "5")
    assert code == 1 and cell(result)["verdict"] == "regressed"


def test_alpha_decides_significance(tmp_path):
    code, result = compare(tmp_path, scores([0.0] * 10), scores([1.0] * 10), "--alpha", "0.001")
    assert code == 0 and cell(result)["verdict"] == "no evidence"  # p = 0.00195 >= 0.001
    assert result["alpha"] == 0.001


def test_an_improvement_is_reported_and_passes(tmp_path, capsys):
    code, result = compare(tmp_path, scores([1.0] * 8 + [0.5, 0.5]), scores([0.0] * 10))
    row = cell(result)
    assert code == 0 and row["verdict"] == "improved" and row["difference_points"] == pytest.approx(90.0)
    assert row["p"] == 2 / 1024
    assert "improved" in capsys.readouterr().out


def test_cells_in_one_side_only_are_listed_and_fail_on_request(tmp_path, capsys):
    base = scores([1.0] * 10) + scores([1.0] * 10, condition="20 lux")
    new = scores([1.0] * 10) + scores([1.0] * 10, condition="75 lux")
    code, result = compare(tmp_path, new, base)
    assert code == 0
    assert cell(result, "20 lux")["verdict"] == "only in baseline"
    assert cell(result, "75 lux")["verdict"] == "only in new"
    assert cell(result, "20 lux")["new"] is None and cell(result, "75 lux")["baseline"] is None
    assert result["counts"]["only in baseline"] == 1 and result["counts"]["only in new"] == 1
    out = capsys.readouterr().out
    assert re.search(r"20 lux .* only in baseline", out) and re.search(r"75 lux .* only in new", out)
    assert "1 only in baseline, 1 only in new" in out

    code, _ = compare(tmp_path, new, base, "--fail-on-missing")
    out = capsys.readouterr().out
    assert code == 1 and "FAIL" in out
    assert "fails the gate: EVLA/PickPlace-v0 | scripted_expert | - | 20 lux: missing in new" in out
    # a cell only in NEW never fails the gate
    code, _ = compare(tmp_path, new, scores([1.0] * 10), "--fail-on-missing")
    assert code == 0


def test_unmatched_episodes_use_the_unpaired_test(tmp_path):
    base = [record(1.0, config=None, seed=s) for s in range(4)]  # random spawns: matched by seed
    new = [record(0.0, config=None, seed=s) for s in range(100, 104)]
    code, result = compare(tmp_path, new, base)
    row = cell(result)
    assert row["test"] == "unpaired permutation, exact" and row["pairs"] == 0
    assert row["p"] == pytest.approx(2 / 70) and row["verdict"] == "regressed" and code == 1
    # the same seeds pair up (config null on both sides)
    code, result = compare(tmp_path, [record(0.0, config=None, seed=s) for s in range(4)], base)
    assert cell(result)["test"] == "paired sign-flip, exact" and cell(result)["pairs"] == 4
    assert cell(result)["p"] == 2 / 16


def test_only_matching_episodes_are_paired(tmp_path, capsys):
    # configs 0..9 in the baseline; NEW ran configs 0..5 and seed 1 of them: 6 pairs
    new = scores([0.0] * 6) + [record(0.0, config=c, seed=1) for c in range(6)]
    code, result = compare(tmp_path, new, scores([1.0] * 10))
    row = cell(result)
    assert row["pairs"] == 6 and row["p"] == 2 / 64 and row["verdict"] == "regressed" and code == 1
    assert row["new"]["n"] == 12 and row["baseline"]["n"] == 10
    assert "(6 pairs)" in capsys.readouterr().out


def test_failed_episodes_count_as_zero_and_are_reported(tmp_path, capsys):
    code, result = compare(tmp_path, scores([None] * 10), scores([1.0] * 10))
    row = cell(result)
    assert code == 1 and row["verdict"] == "regressed" and row["p"] == 2 / 1024
    assert row["new"] == {"mean_points": 0.0, "n": 10, "failed": 10}
    assert "0.0 (n=10, 10 failed)" in capsys.readouterr().out
    code, result = compare(tmp_path, scores([None] + [1.0] * 9), scores([1.0] * 10))
    row = cell(result)
    assert code == 0 and row["new"] == {"mean_points": 90.0, "n": 10, "failed": 1} and row["p"] == 1.0


def test_a_recipe_path_matches_the_baselines_recipe_name(tmp_path):
    new = scores([0.0] * 10, policy=str(tmp_path / "x" / "scripted_expert.json"))
    code, result = compare(tmp_path, new, scores([1.0] * 10))
    (row,) = result["cells"]
    assert row["policy"] == "scripted_expert" and row["verdict"] == "regressed" and code == 1
    # a differently named recipe is a different cell
    code, result = compare(tmp_path, scores([0.0] * 10, policy="/tmp/x/other.json"), scores([1.0] * 10))
    assert [r["verdict"] for r in result["cells"]] == ["only in baseline", "only in new"] and code == 0


def test_two_policies_of_one_name_in_one_run_are_refused(tmp_path, capsys):
    new = scores([1.0] * 2) + scores([1.0] * 2, policy="/tmp/x/scripted_expert.json")
    write_run(tmp_path / "new", new)
    write_run(tmp_path / "base", scores([1.0] * 2))
    assert main(["compare", str(tmp_path / "new"), str(tmp_path / "base")]) == 2
    err = capsys.readouterr().err
    assert "evla-bench: error:" in err and str(tmp_path / "new") in err and "twice" in err


def test_variants_and_tasks_are_separate_cells(tmp_path):
    base = scores([1.0] * 10, variant="5 ms window") + scores([1.0] * 10, variant="20 ms window")
    new = scores([0.0] * 10, variant="5 ms window") + scores([1.0] * 10, variant="20 ms window")
    base += scores([1.0] * 10, task="EVLA/Sorting-v0")
    new += scores([1.0] * 10, task="EVLA/Sorting-v0")
    code, result = compare(tmp_path, new, base)
    verdicts = {(r["task"], r["variant"]): r["verdict"] for r in result["cells"]}
    assert verdicts == {
        (TASK, "5 ms window"): "regressed",
        (TASK, "20 ms window"): "no evidence",
        ("EVLA/Sorting-v0", ""): "no evidence",
    }
    assert code == 1


def test_different_settings_under_one_label_are_noted(tmp_path, capsys):
    new = scores([1.0] * 10)
    for r in new:
        r["job"]["env_kwargs"] = {"width": 86, "height": 64}
    code, result = compare(tmp_path, new, scores([1.0] * 10))
    assert code == 0 and len(result["notes"]) == 1 and "different settings" in result["notes"][0]
    assert "note: cell EVLA/PickPlace-v0 | scripted_expert | - | 200 lux: the sides ran" in capsys.readouterr().out


# ---------------------------------------------------------------- input


def test_a_results_file_or_an_unfinished_runs_jsonl_is_accepted(tmp_path):
    base = write_run(tmp_path / "base", scores([1.0] * 10))
    unfinished = tmp_path / "unfinished"
    unfinished.mkdir()
    (unfinished / "results.jsonl").write_text("".join(json.dumps(r) + "\n" for r in scores([0.0] * 10)))
    assert main(["compare", str(unfinished), str(base / "results.json")]) == 1
    assert main(["compare", str(unfinished / "results.jsonl"), str(base)]) == 1


def put(name, content):
    """A maker of a bad input: a file ``name`` holding ``content`` (None: nothing is written)."""

    def make(folder: Path) -> Path:
        if content is not None:
            (folder / name).write_text(content if isinstance(content, str) else json.dumps(content))
        return folder / name

    return make


@pytest.mark.parametrize(
    "make, says",
    [
        (put("nowhere", None), "does not exist"),
        (put("", None), "holds no results.json or results.jsonl"),  # the folder itself, empty
        (put("sensors.json", {"benchmark": "sensors"}), "got 'sensors'"),
        (put("results.json", "{not json"), "not JSON"),
        (put("list.json", [1, 2]), "not an evla-bench run result"),
        (put("r.json", {"benchmark": "run", "records": []}), "no episode records"),
        (put("r.json", {"benchmark": "run", "records": [{"status": "ok"}]}), "record 1: job None"),
        (put("r.json", {"benchmark": "run", "records": [{"status": "ok", "job": {}}]}), "job lacks 'task'"),
        (put("r.json", {"benchmark": "run", "records": [record(1.5)]}), "score 1.5"),
        (put("results.jsonl", "not a record\n"), "malformed results file"),
    ],
)
@pytest.mark.parametrize("side", ["new", "baseline"])
def test_bad_input_is_named_with_exit_2(tmp_path, capsys, make, says, side):
    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    bad = make(bad_dir)
    good = write_run(tmp_path / "good", scores([1.0] * 2))
    args = [str(bad), str(good)] if side == "new" else [str(good), str(bad)]
    assert main(["compare", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("evla-bench: error: ") and repr(str(bad)) in err and says in err


@pytest.mark.parametrize("option, value", [("--threshold", "-1"), ("--threshold", "ten"), ("--threshold", "inf")])
def test_bad_threshold_is_named(tmp_path, capsys, option, value):
    run = write_run(tmp_path / "run", scores([1.0] * 2))
    with pytest.raises(SystemExit) as exit_:
        main(["compare", str(run), str(run), option, value])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument --threshold: threshold must be" in err and repr(value) in err


@pytest.mark.parametrize("value", ["0", "1", "1.5", "-0.1", "nan", "often"])
def test_bad_alpha_is_named(tmp_path, capsys, value):
    run = write_run(tmp_path / "run", scores([1.0] * 2))
    with pytest.raises(SystemExit) as exit_:
        main(["compare", str(run), str(run), "--alpha", value])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument --alpha: alpha must be" in err and repr(value) in err


def test_markdown_into_a_directory_is_refused(tmp_path, capsys):
    run = write_run(tmp_path / "run", scores([1.0] * 2))
    assert main(["compare", str(run), str(run), "--markdown", str(tmp_path)]) == 2
    assert "--markdown" in capsys.readouterr().err


# ---------------------------------------------------------------- output


def text_rows(out: str) -> list[list[str]]:
    lines = out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("task "))
    rows = []
    for line in lines[start + 2 :]:
        if not line.strip():
            break
        rows.append(re.split(r"\s{2,}", line.strip()))
    return [re.split(r"\s{2,}", lines[start].strip())] + rows


def markdown_rows(text: str) -> list[list[str]]:
    table = [line for line in text.splitlines() if line.startswith("|")]
    rows = [[c.strip() for c in line.strip("|").split(" | ")] for line in table]
    return [rows[0]] + rows[2:]  # without the alignment row


def test_markdown_table_has_the_text_tables_rows(tmp_path, capsys):
    base = scores([1.0] * 10) + scores([1.0] * 10, condition="20 lux") + scores([0.0] * 10, condition="40 lux")
    new = scores([0.0] * 10) + scores([None] + [1.0] * 9, condition="20 lux") + scores([1.0] * 3, condition="75 lux")
    write_run(tmp_path / "new", new)
    write_run(tmp_path / "base", base)
    md = tmp_path / "summary" / "step.md"
    assert main(["compare", str(tmp_path / "new"), str(tmp_path / "base"), "--markdown", str(md)]) == 1
    out = capsys.readouterr().out
    text, markdown = text_rows(out), markdown_rows(md.read_text())
    assert markdown == text
    assert len(text) == 5 and all(len(row) == 10 for row in text)
    assert text[0][:4] == ["task", "policy", "variant", "condition"] and text[0][-2:] == ["p", "verdict"]
    assert [row[-1] for row in text[1:]] == ["regressed", "no evidence", "only in baseline", "only in new"]
    assert text[2][5] == "90.0 (n=10, 1 failed)"
    summary = next(line for line in out.splitlines() if line.startswith("2 cell(s) compared"))
    assert f"**{summary}**" in md.read_text() and summary.endswith("FAIL")


def test_report_tables_are_unchanged_by_the_shared_grouping():
    committed = json.loads((REPO / "benchmarks" / "results" / "main" / "results.json").read_text())
    tables = report.cells(committed["records"], [r["job"] for r in committed["records"]])
    assert json.dumps(tables) == json.dumps(committed["tables"])  # same cells, values and order


# ---------------------------------------------------------------- one real run


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("real") / "tiny"
    preset = Preset("tiny", "one lux level", (Condition("200 lux", 200.0),))
    run_sweep(
        preset,
        ["scripted_expert"],
        out,
        configs=[0, 1],
        env_kwargs={"width": 86, "height": 64},
        executor="inprocess",
        progress=False,
    )
    return out


def test_a_real_run_compared_with_itself_passes(real_run, tmp_path, capsys):
    out_json = tmp_path / "self.json"
    code = main(["compare", str(real_run), str(real_run / "results.json"), "--json", str(out_json)])
    out = capsys.readouterr().out
    print(out)
    assert code == 0
    result = json.loads(out_json.read_text())
    (row,) = result["cells"]
    assert (row["task"], row["policy"], row["variant"], row["condition"]) == (TASK, "scripted_expert", "", "200 lux")
    assert row["verdict"] == "no evidence" and row["p"] == 1.0 and row["difference_points"] == 0.0
    assert row["pairs"] == 2 and row["baseline"]["n"] == row["new"]["n"] == 2
    assert result["exit_code"] == 0 and result["underpowered"] == 1  # 2 pairs: p >= 0.5 at best
    assert "PASS" in out and "too few episodes" in out


def test_a_real_run_against_a_collapsed_copy(real_run, tmp_path):
    result = json.loads((real_run / "results.json").read_text())
    for r in result["records"]:
        r["score"] = 0.0
    collapsed = tmp_path / "collapsed"
    collapsed.mkdir()
    (collapsed / "results.json").write_text(json.dumps(result))
    out_json = tmp_path / "c.json"
    # only 2 configurations: the drop is reported, but 2 pairs can never reach p < 0.05
    assert main(["compare", str(collapsed), str(real_run), "--json", str(out_json)]) == 0
    (row,) = json.loads(out_json.read_text())["cells"]
    assert row["difference_points"] == -100.0 and row["p"] == 0.5 and row["verdict"] == "no evidence"
    assert main(["compare", str(collapsed), str(real_run), "--alpha", "0.6"]) == 1
