"""evla-bench: arguments are validated with clear errors; statistics helpers are right."""

import json
import signal
import subprocess
import sys
import time

import pytest

from evla_sim.bench.cli import build_parser, main
from evla_sim.bench.stats import bootstrap_mean_interval, wilson_interval


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "evla_sim.bench.cli", *args], capture_output=True, text=True, cwd=cwd, check=False
    )


def test_unknown_task_lists_the_known_ones():
    out = run_cli("expert", "--task", "EVLA/Juggling-v0")
    assert out.returncode == 2
    assert "unknown task 'EVLA/Juggling-v0'; known: " in out.stderr and "EVLA/PickPlace-v0" in out.stderr


@pytest.mark.parametrize("bad", ["-1", "nan", "dark"])
def test_bad_lux_is_named(bad):
    out = run_cli("expert", "--lux", bad)
    assert out.returncode == 2 and repr(bad) in out.stderr


def test_bad_configs_are_named():
    with pytest.raises(SystemExit, match="--configs must be 'all' or comma-separated integers; got 'x,1'"):
        main(["expert", "--configs", "x,1", "--no-progress"])


def test_json_path_that_is_a_directory_is_refused(tmp_path, capsys):
    assert main(["sensors", "--json", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_unknown_command_fails():
    with pytest.raises(SystemExit):
        build_parser().parse_args(["juggle"])


def test_expert_benchmark_writes_a_parseable_result(tmp_path):
    path = tmp_path / "expert.json"
    out = run_cli(
        "expert", "--lux", "200", "--configs", "1", "--workers", "1", "--no-progress", "--json", str(path), cwd=tmp_path
    )
    assert out.returncode == 0, out.stderr
    kept = tmp_path / "evla-runs" / "expert"  # the default run folder is kept, and named
    assert (kept / "results.jsonl").is_file() and (kept / "heatmap.png").is_file()
    assert "wrote evla-runs/expert/results.json" in out.stdout
    result = json.loads(path.read_text())
    (cell,) = result["tables"]["EVLA/PickPlace-v0"]["scripted_expert"].values()
    assert cell["n"] == 1 and cell["mean_pct"] == 100.0
    assert result["context"]["git_commit"] and result["context"]["packages"]["mujoco"]
    assert "scripted expert" in out.stdout and "200 lux" in out.stdout


def test_wilson_interval():
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and 0.69 < lo < 0.73  # the textbook 0.72 for 10/10
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(1 - hi)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_bootstrap_interval_brackets_the_mean_and_is_reproducible():
    values = [1.0, 0.5, 1.0, 0.0, 1.0, 1.0, 0.5, 1.0]
    lo, hi = bootstrap_mean_interval(values)
    assert lo < sum(values) / len(values) < hi
    assert (lo, hi) == bootstrap_mean_interval(values)


@pytest.mark.parametrize("bad", ["0", "-5", "ten"])
def test_bad_max_episode_steps_are_named(bad):
    out = run_cli("run", "--max-episode-steps", bad)
    assert out.returncode == 2 and "--max-episode-steps" in out.stderr and repr(bad) in out.stderr


def test_pipeline_status_and_bad_names(tmp_path):
    out = run_cli("pipeline", "--status", "--root", str(tmp_path))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].split() == ["stage", "name", "status", "progress", "seconds"]
    assert any(line.split()[:3] == ["record", "pickplace-200lux", "todo"] for line in lines)
    assert any(line.split()[:4] == ["evaluate", "lowlight", "todo", "0/720"] for line in lines)
    out = run_cli("pipeline", "--only", "nonsense", "--root", str(tmp_path))
    assert out.returncode == 2 and "unknown name(s) ['nonsense']" in out.stderr and "Traceback" not in out.stderr


def test_table1_main_job_scores_the_committed_policies_beside_the_paper(tmp_path):
    """The main job's whole path on one configuration at 20 lux, episodes cut at 15 steps: every
    committed policy loads and runs, the paper's Tab. 1 rows print beside the sim's, and the
    results folder is kept and named."""
    out = run_cli(
        "table1", "--lux", "20", "--configs", "3", "--max-episode-steps", "15", "--workers", "1", "--no-progress",
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    kept = tmp_path / "evla-runs" / "table1"
    result = json.loads((kept / "results.json").read_text())
    assert result["episodes"] == 4 and result["failed"] == 0
    assert {r["job"]["policy"] for r in result["records"]} == {"image_only", "overlay", "adapter", "scripted_expert"}
    assert all(r["steps"] <= 15 and r["job"]["condition"]["lux"] == 20 for r in result["records"])
    assert "| Image only | paper | 100 | 80 | 70 | 35 | 0 | 0 |" in out.stdout
    assert "| Event adapter | paper | 100 | 100 | 95 | 90 | 90 | 90 |" in out.stdout
    for policy in ("image_only", "overlay", "adapter", "scripted_expert"):
        assert f"| {policy} | sim | - | - | - | - | - | " in out.stdout  # only the 20-lux cell ran
    assert f"heatmap: {kept.relative_to(tmp_path) / 'heatmap.png'}" in out.stdout
    assert (kept / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_table1_refuses_a_level_outside_tab1():
    out = run_cli("table1", "--lux", "50", "--no-progress")
    assert out.returncode == 2
    assert "no condition at 50 lux; its levels: 75, 40, 35, 30, 25, 20" in out.stderr


def test_ctrl_c_stops_a_sweep_with_a_message_and_keeps_its_episodes(tmp_path):
    out = tmp_path / "sweep"
    args = ["run", "--preset", "smoke", "--policy", "scripted_expert", "--configs", "0,1,2,3,4", "--width", "86"]
    args += ["--height", "64", "--workers", "1", "--out", str(out), "--no-progress"]
    # A shell's background job (nohup ... &, as CI may run) ignores SIGINT, and a child inherits
    # that; a handler here instead resets to the default in the child, which Python turns into
    # KeyboardInterrupt.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        child = subprocess.Popen(
            [sys.executable, "-m", "evla_sim.bench.cli", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    finally:
        signal.signal(signal.SIGINT, previous)
    results, deadline = out / "results.jsonl", time.monotonic() + 300
    while not (results.is_file() and results.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.2)  # until the first episode is saved
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=120)
    assert child.returncode == 130 and "Traceback" not in err, err
    assert f"interrupted; the finished episodes are saved in {out}/results.jsonl" in err
    saved = [json.loads(line) for line in results.read_text().splitlines()]
    assert 1 <= len(saved) < 10 and all(r["status"] == "ok" for r in saved)
