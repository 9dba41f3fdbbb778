"""evla-bench: arguments are validated with clear errors; statistics helpers are right."""

import json
import subprocess
import sys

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
