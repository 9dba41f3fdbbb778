"""evla-bench: arguments are validated with clear errors; statistics helpers are right."""

import json
import signal
import subprocess
import sys
import time

import pytest

from evla_sim.bench.cli import build_parser, main
from evla_sim.bench.sweeps.stats import bootstrap_mean_interval, wilson_interval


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


def _no_sweep(*args, **kwargs):
    raise AssertionError("the checks let a bad argument through: the sweep started")


def refused(capsys, monkeypatch, tmp_path, *args) -> str:
    """``evla-bench run ARGS`` (the smoke preset) refused before any work: exit status 2, the
    argparse-style error line (returned), no sweep started, nothing written to --out."""
    monkeypatch.setattr("evla_sim.bench.sweeps.run_sweep.Sweep.run", _no_sweep)
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as stop:
        main(["run", "--preset", "smoke", "--no-progress", "--out", str(out), *args])
    assert stop.value.code == 2 and not out.exists()
    err = capsys.readouterr().err
    assert err.startswith("usage: evla-bench run") and "Traceback" not in err
    (line,) = [ln for ln in err.splitlines() if ln.startswith("evla-bench run: error: ")]
    return line.removeprefix("evla-bench run: error: ")


@pytest.mark.parametrize(
    "args, message",
    [
        (["--configs", "42"], "--configs 42: EVLA/PickPlace-v0 has 10 fixed configurations, 0-9 (or 'all'); got 42"),
        (
            ["--configs", "3,-1"],
            "--configs 3,-1: EVLA/PickPlace-v0 has 10 fixed configurations, 0-9 (or 'all'); got -1",
        ),
        (["--configs", "1,x"], "--configs must be 'all' or comma-separated integers; got '1,x'"),
        (["--seeds", "0", "-1"], "--seeds -1: reset seeds must be integers >= 0"),
        (["--configs", "0,3,0"], "--configs 0,3,0: 0 is given twice; give each once"),
        (["--seeds", "1", "2", "1"], "--seeds 1 2 1: 1 is given twice; give each once"),
        (["--workers", "0"], "--workers 0: the number of worker processes must be >= 1"),
        (["--random", "-3"], "--random -3: the number of random spawns per cell must be >= 0"),
        (["--retries", "-1"], "--retries -1: the number of retries of a failed episode must be >= 0"),
        (["--rerun-failed-only"], "--rerun-failed-only keeps only some of --rerun's recordings: give --rerun DIR"),
        (["--lux", "30"], "--lux 30: preset 'smoke' has no condition at 30 lux; its levels: 200, 20"),
        (["--random", "5", "--configs", "0,3"], "--random 5 draws random spawns in place of the fixed configurations"),
    ],
)
def test_run_refuses_bad_numbers_before_any_work(args, message, capsys, monkeypatch, tmp_path):
    assert refused(capsys, monkeypatch, tmp_path, *args).startswith(message)


@pytest.mark.parametrize("flag", ["--width", "--height"])
@pytest.mark.parametrize("value, reason", [("0", "must be an integer >= 1; got 0"), ("-10", ">= 1; got -10"),
                                           ("5000", "must fit the model's offscreen framebuffer")])  # fmt: skip
def test_run_refuses_a_frame_size_the_env_refuses(flag, value, reason, capsys, monkeypatch, tmp_path):
    """The env's own kwargs check judges --width and --height (one env made per task)."""
    line = refused(capsys, monkeypatch, tmp_path, flag, value)
    assert line.startswith(f"{flag} {value}: EVLA/PickPlace-v0 refuses it: ") and reason in line


def test_run_names_both_frame_flags_when_the_env_refuses_them(capsys, monkeypatch, tmp_path):
    line = refused(capsys, monkeypatch, tmp_path, "--width", "5000", "--height", "64")
    assert line.startswith("--width 5000 --height 64: EVLA/PickPlace-v0 refuses them: ") and "got 5000x64" in line


@pytest.mark.parametrize(
    "item, message",
    [
        ("dvs_noise", "--env-kwarg 'dvs_noise': give NAME=VALUE, e.g. dvs_noise=false"),
        ("lux=5", "--env-kwarg 'lux=5': lux is set by --preset/--lux (each condition sets it), not here"),
        ("width=64", "--env-kwarg 'width=64': width is set by --width, not here"),
        ("dvs_noise=no", "--env-kwarg dvs_noise=no: EVLA/PickPlace-v0 refuses it: dvs_noise must be True or False"),
        ("colour=1", "--env-kwarg colour=1: EVLA/PickPlace-v0 refuses it: "),
    ],
)
def test_run_refuses_a_bad_env_kwarg_naming_it(item, message, capsys, monkeypatch, tmp_path):
    assert refused(capsys, monkeypatch, tmp_path, "--env-kwarg", item).startswith(message)


def test_run_refuses_an_env_kwarg_given_twice(capsys, monkeypatch, tmp_path):
    line = refused(capsys, monkeypatch, tmp_path, "--env-kwarg", "dvs_noise=false", "--env-kwarg", "dvs_noise=true")
    assert line == "--env-kwarg 'dvs_noise=true': dvs_noise is given twice; give it once"


def test_run_passes_env_kwargs_to_every_episode_and_records_them(tmp_path):
    """``--env-kwarg`` values are JSON (false is a bool, not the string "false") and reach the env."""
    out = tmp_path / "run"
    argv = ["run", "--preset", "smoke", "--no-progress", "--executor", "inprocess", "--configs", "0", "--lux", "20",
            "--width", "86", "--height", "64", "--max-episode-steps", "5", "--policy", "scripted_expert",
            "--env-kwarg", "dvs_noise=false", "--env-kwarg", 'sensor_overrides={"dvs": {"threshold_on": 0.3}}',
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    (record,) = json.loads((out / "results.json").read_text())["records"]
    assert record["env_kwargs"]["dvs_noise"] is False
    assert record["env_kwargs"]["sensor_overrides"] == {"dvs": {"threshold_on": 0.3}}


def test_run_refuses_a_bad_argument_with_exit_2_and_no_traceback(tmp_path):
    out = run_cli("run", "--preset", "smoke", "--random", "-3", "--out", str(tmp_path / "never"))
    assert out.returncode == 2 and "Traceback" not in out.stderr and not (tmp_path / "never").exists()
    assert out.stderr.splitlines()[-1] == (
        "evla-bench run: error: --random -3: the number of random spawns per cell must be >= 0 (0: the fixed "
        "configurations)"
    )


def write_recipe(folder, name="probe", **fields) -> str:
    """A recipe file for tests/bench/probe_policy.py (kind entry_point), ``fields`` changed."""
    recipe = {
        "name": name,
        "kind": "entry_point",
        "entry_point": "tests.bench.probe_policy:make",
        "description": "test double",
        "event_frame": {},
        "options": {"log_dir": str(folder)},
        **fields,
    }
    path = folder / f"{name}.json"
    path.write_text(json.dumps(recipe))
    return str(path)


def test_run_prints_each_failed_episodes_reason_on_the_console(capsys, tmp_path):
    """The console used to say only "[1 failed]"; the reason was in results.json alone."""
    path = write_recipe(tmp_path, "gives_up", entry_point="tests.bench.probe_policy:make_giving_up")
    argv = ["run", "--preset", "smoke", "--no-progress", "--executor", "inprocess", "--configs", "0,5",
            "--lux", "200", "--width", "86", "--height", "64", "--policy", path, "--out", str(tmp_path / "run")]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "failed episodes, by reason:\n  2 episodes: RuntimeError: the probe gives up after 3 steps" in err
    assert "second line" not in err


@pytest.mark.parametrize(
    "fields, reason",
    [
        ({"entry_point": "tests.bench.probe_policy:nope"}, "cannot load entry point 'tests.bench.probe_policy:nope'"),
        ({"entry_point": "tests.bench.no_such_module:make"}, "No module named 'tests.bench.no_such_module'"),
        ({"event_frame": {"window": "sliding"}}, "bad event_frame: event window must be one of"),
        ({"options": {"log_dir": "x", "colour": "red"}}, "its policy does not build: "),
        ({"options": ["log_dir"]}, "options must be a JSON object"),
        ({"kind": "magic"}, "has kind 'magic'"),
    ],
)
def test_run_refuses_a_bad_recipe_naming_its_file(fields, reason, capsys, monkeypatch, tmp_path):
    path = write_recipe(tmp_path, **fields)
    line = refused(capsys, monkeypatch, tmp_path, "--policy", "scripted_expert", path)
    assert line.startswith(f"--policy: policy recipe {path}") and reason in line, line
    if "colour" in str(fields):
        assert "colour" in line  # the factory's own complaint, once, before any episode


def test_run_refuses_a_learned_recipe_without_checkpoint_unless_it_asks_for_random_weights(
    capsys, monkeypatch, tmp_path
):
    """An untrained E-VLA policy is scored only when its recipe says "random_weights": true."""
    tiny = {"image_height": 24, "image_width": 32, "vit_dim": 32, "vit_depth": 2, "vit_heads": 2, "patch_size": 8,
            "chunk_size": 4, "n_action_steps": 4, "head_hidden_dim": 32}  # fmt: skip
    learned = {"entry_point": "evla_sim.policies.evla.rollout_policy:make_evla_policy", "checkpoint": None}
    path = write_recipe(tmp_path, "untrained", **learned, options={"fusion": "adapter", **tiny})
    line = refused(capsys, monkeypatch, tmp_path, "--policy", path)
    assert line.startswith(f"--policy: policy recipe {path} runs ") and '"random_weights": true' in line

    path = write_recipe(tmp_path, "random", **learned, options={"fusion": "adapter", "random_weights": True, **tiny})
    sentinel = "checks passed: the sweep starts"
    monkeypatch.setattr("evla_sim.bench.sweeps.run_sweep.Sweep.run", lambda *a, **k: pytest.fail(sentinel))
    with pytest.raises(pytest.fail.Exception, match=sentinel):
        main(["run", "--preset", "smoke", "--policy", path, "--width", "86", "--height", "64", "--no-progress"])


def damaged_checkpoint(tmp_path, change) -> str:
    """A copy of the committed image_only checkpoint with ``change`` applied to its config.json
    (a dict of new fields, or a string for the whole file)."""
    import shutil

    from evla_sim.paths import data_dir

    folder = tmp_path / "damaged"
    shutil.copytree(data_dir("policies") / "checkpoints" / "image_only", folder)
    config = folder / "config.json"
    text = change if isinstance(change, str) else json.dumps({**json.loads(config.read_text()), **change})
    config.write_text(text)
    return str(folder)


@pytest.mark.parametrize(
    "change, reason",
    [
        ('{"type": "evla", ', "is not readable JSON: Expecting property name enclosed in double quotes"),
        ({"chunk_size": -3}, "is not a valid 'evla' policy config: Couldn't instantiate class EvlaConfig"),
        ({"colour": "red"}, "The fields `colour` are not valid for EvlaConfig"),
    ],
)
def test_run_refuses_a_damaged_checkpoint_naming_its_config_file(change, reason, capsys, monkeypatch, tmp_path):
    folder = damaged_checkpoint(tmp_path, change)
    line = refused(capsys, monkeypatch, tmp_path, "--policy", folder)
    assert f"checkpoint config {folder}/config.json " in line and reason in line, line
    if change == {"chunk_size": -3}:
        assert "chunk_size must be a positive integer; got -3" in line  # draccus's cause, spelled out
    recipe = write_recipe(tmp_path, "from_recipe", entry_point="evla_sim.policies.evla.rollout_policy:make_evla_policy",
                          checkpoint=folder, event_frame=None, options={})  # fmt: skip
    line = refused(capsys, monkeypatch, tmp_path, "--policy", recipe)
    assert line.startswith(f"--policy {recipe}: checkpoint config {folder}/config.json ") and reason in line, line


def test_run_refuses_options_a_checkpoint_policy_does_not_take(capsys, monkeypatch, tmp_path):
    """A learned family's factory takes **options: building the policy once judges them."""
    from evla_sim.paths import data_dir

    committed = json.loads((data_dir("policies") / "image_only.json").read_text())
    checkpoint = str(data_dir("policies") / committed["checkpoint"])
    path = write_recipe(tmp_path, "image_only_bogus", entry_point=committed["entry_point"], event_frame=None,
                        checkpoint=checkpoint, options={"n_action_steps": 3, "bogus": 1})  # fmt: skip
    line = refused(capsys, monkeypatch, tmp_path, "--policy", path)
    assert line.startswith(f"--policy: policy recipe {path}: its policy does not build: ") and "['bogus']" in line
