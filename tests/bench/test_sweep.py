"""The sweep runner: identical results on every executor (a real local Ray included), resume
after a kill, retries, failures reported, clear errors."""

import json
import os

import pytest

from evla_sim.bench.paper.evaluations import get_preset
from evla_sim.bench.sweeps.presets import Condition, Preset
from evla_sim.bench.sweeps.run_sweep import Sweep, run_sweep
from evla_sim.bench.sweeps.sweep import execute, execution_order, plan_jobs, run_job
from evla_sim.records import ResultsFile

SMALL = {"width": 86, "height": 64}
TINY = Preset("tiny", "two lux levels", (Condition("200 lux", 200.0), Condition("20 lux", 20.0)))


def tiny_jobs():
    return plan_jobs(TINY, ["scripted_expert"], configs=[0], env_kwargs=SMALL)


def collect(executor, jobs, **kwargs):
    records = []
    execute(jobs, executor, records.append, **kwargs)
    return {r["key"]: r for r in records}


def essentials(records):
    return {k: (r["status"], r["score"], r["steps"], r["events"], r["stages"]) for k, r in records.items()}


def test_same_jobs_same_results_on_every_executor():
    jobs = tiny_jobs()
    inprocess = collect("inprocess", jobs)
    pool = collect("pool", jobs, workers=2)
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = collect("ray", jobs)
    finally:
        ray.shutdown()
    assert set(inprocess) == {j.key for j in jobs}
    assert all(r["score"] == 1.0 for r in inprocess.values())
    assert essentials(pool) == essentials(inprocess)
    assert essentials(on_ray) == essentials(inprocess)
    pids = {r["worker_pid"] for r in pool.values()}
    assert all(isinstance(p, int) for p in pids) and os.getpid() not in pids  # episodes ran in the workers


def flaky_runner(job):
    """Fails the first attempt of every job (a marker file per job), then runs it for real."""
    marker = os.path.join(os.environ["EVLA_TEST_MARKERS"], job.key.replace("/", "_").replace("|", "_"))
    if not os.path.exists(marker):
        open(marker, "w").close()
        raise RuntimeError("transient failure")
    return run_job(job)


def broken_runner(job):
    raise RuntimeError(f"always fails: {job.condition.label}")


def dying_runner(job):
    os._exit(3)  # the worker process dies without a word


def dies_once_at_200_lux(job):
    """The worker running the 200 lux job dies the first time; everything else runs normally."""
    marker = os.path.join(os.environ["EVLA_TEST_MARKERS"], "died")
    if job.condition.lux == 200.0 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(3)
    return run_job(job)


@pytest.mark.parametrize("executor", ["inprocess", "pool"])
def test_a_failed_episode_is_retried(executor, tmp_path, monkeypatch):
    monkeypatch.setenv("EVLA_TEST_MARKERS", str(tmp_path))
    records = collect(executor, tiny_jobs()[:1], retries=1, runner=flaky_runner, workers=1)
    (record,) = records.values()
    assert record["status"] == "ok" and record["score"] == 1.0


@pytest.mark.parametrize(
    "executor, runner, message",
    [
        ("inprocess", broken_runner, "always fails: 200 lux"),
        ("pool", broken_runner, "always fails: 200 lux"),
        ("pool", dying_runner, "worker process died"),
    ],
)
def test_an_episode_that_keeps_failing_is_reported_not_dropped(executor, runner, message):
    jobs = tiny_jobs()[:1]
    records = collect(executor, jobs, retries=2, runner=runner, workers=1)
    (record,) = records.values()
    assert record["status"] == "failed" and record["attempts"] == 3 and message in record["error"]


def test_a_dying_worker_loses_no_other_episode(tmp_path, monkeypatch):
    monkeypatch.setenv("EVLA_TEST_MARKERS", str(tmp_path))
    jobs = plan_jobs(TINY, ["scripted_expert"], configs=[0, 1], env_kwargs=SMALL)
    records = collect("pool", jobs, retries=1, runner=dies_once_at_200_lux, workers=2)
    assert set(records) == {j.key for j in jobs}
    assert all(r["status"] == "ok" and r["score"] == 1.0 for r in records.values())


def test_a_killed_run_resumes_without_losing_or_double_counting(tmp_path):
    out = tmp_path / "run"
    first = run_sweep(
        TINY, ["scripted_expert"], out, configs=[0, 1], env_kwargs=SMALL, executor="inprocess", progress=False
    )
    assert first["episodes"] == 4
    # simulate a kill: keep two finished lines and half of the third
    lines = (out / "results.jsonl").read_text().splitlines(keepends=True)
    (out / "results.jsonl").write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])
    again = run_sweep(
        TINY,
        ["scripted_expert"],
        out,
        configs=[0, 1],
        env_kwargs=SMALL,
        executor="inprocess",
        resume=True,
        progress=False,
    )
    assert again["episodes_this_invocation"] == 2 and again["episodes"] == 4
    records = ResultsFile(out / "results.jsonl").load()
    assert len(records) == 4 and len((out / "results.jsonl").read_text().splitlines()) == 4
    assert [r["score"] for r in again["records"]] == [r["score"] for r in first["records"]]
    for name in ("results.json", "results.csv", "table.txt", "heatmap.png"):
        assert (out / name).stat().st_size > 0
    table = (out / "table.txt").read_text()
    assert "scripted_expert" in table and "200 lux" in table and "n=2" in table
    summary = json.loads((out / "results.json").read_text())
    assert summary["context"]["git_commit"] and summary["policies"]["scripted_expert"]["sha256"]
    assert summary["records"][0]["env_kwargs"] == {**SMALL, "lux": 200.0, "exposure_s": 0.010}


def test_one_sweep_object_runs_resumes_and_reports_an_unfinished_run(tmp_path):
    """The Sweep that ran a folder is the one that reports what it holds so far: the report of
    a run cut after one episode says partial, 1 of 2, with that episode's record unchanged."""
    sweep = Sweep(TINY, ["scripted_expert"], configs=[0], env_kwargs=SMALL)
    assert sweep.policies == ("scripted_expert",) and sweep.configs == (0,)
    assert [j.key for j in sweep.jobs()] == [j.key for j in tiny_jobs()]
    out = tmp_path / "run"
    full = sweep.run(out, executor="inprocess", progress=False)
    first = (out / "results.jsonl").read_text().splitlines()[0]
    (out / "results.jsonl").write_text(first + "\n")
    partial = sweep.report(out)
    assert partial["partial"] and (partial["episodes"], partial["episodes_planned"]) == (1, 2)
    assert partial["records"] == [r for r in full["records"] if r["key"] == json.loads(first)["key"]]
    assert (out / "table.txt").read_text().startswith("partial: 1 of 2 planned episodes")
    with pytest.raises(ValueError, match="holds 1 job"):  # another sweep's folder
        Sweep(TINY, ["scripted_expert"], configs=[1], env_kwargs=SMALL).report(out)
    with pytest.raises(ValueError, match="no episode of this sweep has run"):
        sweep.report(tmp_path / "empty")


def test_an_existing_run_needs_resume_and_the_same_plan(tmp_path):
    out = tmp_path / "run"
    run_sweep(TINY, ["scripted_expert"], out, configs=[0], env_kwargs=SMALL, executor="inprocess", progress=False)
    with pytest.raises(ValueError, match="already exists: pass --resume"):
        run_sweep(TINY, ["scripted_expert"], out, configs=[0], env_kwargs=SMALL, executor="inprocess", progress=False)
    with pytest.raises(ValueError, match="different sweep"):
        run_sweep(
            TINY,
            ["scripted_expert"],
            out,
            configs=[0, 1],
            env_kwargs=SMALL,
            executor="inprocess",
            resume=True,
            progress=False,
        )
    lines = (out / "results.jsonl").read_text()
    with pytest.raises(ValueError, match=r"a resume must keep them"):  # the same jobs at another frame size
        run_sweep(
            TINY,
            ["scripted_expert"],
            out,
            configs=[0],
            env_kwargs={**SMALL, "width": SMALL.get("width", 346) + 2},
            executor="inprocess",
            resume=True,
            progress=False,
        )
    assert (out / "results.jsonl").read_text() == lines  # nothing mixed in


def test_a_malformed_results_file_names_the_line(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text('{"key": "a", "status": "ok"}\nnot json\n{"key": "b", "status": "ok"}\n')
    with pytest.raises(ValueError, match="line 2"):
        ResultsFile(path).load()
    path.write_text('{"key": "a", "status": "ok"}\n{"key": "a", "status": "ok"}\n')
    with pytest.raises(ValueError, match="twice"):
        ResultsFile(path).load()


def test_unknown_names_list_what_exists():
    with pytest.raises(
        ValueError, match="unknown preset 'dark'; available: main, smoke, competence, lowlight, extreme, blur"
    ):
        get_preset("dark")
    with pytest.raises(ValueError, match="unknown executor 'slurm'; available: inprocess, pool, ray"):
        execute([], "slurm", print)
    from evla_sim.policies import load_recipe

    with pytest.raises(
        ValueError,
        match=r"unknown policy recipe 'evla_adapter'; available: (\w+, )*scripted_expert",
    ):
        load_recipe("evla_adapter")


def test_presets_mirror_the_paper():
    assert [c.lux for c in get_preset("lowlight").conditions] == [75, 40, 35, 30, 25, 20]
    assert [c.lux for c in get_preset("extreme").conditions] == [15, 10, 8, 6, 4, 2]
    blur = get_preset("blur").conditions
    assert [c.exposure_s for c in blur] == [0.1, 0.2, 0.3, 0.4, 0.5, 1.0]
    assert all(abs(c.lux * c.exposure_s - 2.0) < 1e-9 for c in blur)  # brightness of 200 lux x 10 ms
    assert len(get_preset("windows").variants) == 6 and len(get_preset("representations").variants) == 4


def test_every_paper_table_runs_a_preset_evla_bench_run_takes_by_its_name():
    """A table's preset is defined beside its evaluation, once: ``--preset NAME`` runs the same one."""
    from evla_sim.bench.paper.evaluations import EVALUATIONS

    for plan in EVALUATIONS:
        assert get_preset(plan.preset.name) is plan.preset, plan.name
    assert get_preset("blur").tasks == ("EVLA/PickPlace-v0", "EVLA/Sorting-v0")


def test_rerun_dir_saves_one_recording_per_episode_or_per_failure(tmp_path):
    from tests.viz.rrd import read_rrd

    out, rrd = tmp_path / "run", tmp_path / "rrd"
    result = run_sweep(
        TINY,
        ["scripted_expert"],
        out,
        configs=[0],
        env_kwargs=SMALL,
        executor="inprocess",
        progress=False,
        rerun_dir=str(rrd),
    )
    files = sorted(rrd.glob("*.rrd"))
    assert len(files) == 2 and all(f.stat().st_size > 10_000 for f in files)
    assert sorted(r["rerun_recording"] for r in result["records"]) == [str(f) for f in files]
    for record in result["records"]:  # Rerun's own reader sees the episode's final score
        score = read_rrd(record["rerun_recording"])["/task/score"].series("Scalars:scalars")
        assert score[-1][0] == record["score"]
    only_failed = run_sweep(
        TINY,
        ["scripted_expert"],
        tmp_path / "run2",
        configs=[0],
        env_kwargs=SMALL,
        executor="inprocess",
        progress=False,
        rerun_dir=str(tmp_path / "rrd2"),
        rerun_failed_only=True,
    )
    assert all(r["is_success"] for r in only_failed["records"])
    assert not list((tmp_path / "rrd2").glob("*.rrd"))  # every episode succeeded: nothing kept


def probe_recipe(tmp_path, event_frame: dict | None = None) -> str:
    """A recipe file (kind entry_point) for tests/bench/probe_policy.py, logging into tmp_path."""
    (tmp_path / "frames").mkdir(exist_ok=True)
    recipe = {
        "name": "frame_probe",
        "kind": "entry_point",
        "entry_point": "tests.bench.probe_policy:make",
        "description": "test double",
        "event_frame": event_frame or {},
        "options": {"log_dir": str(tmp_path / "frames")},
    }
    path = tmp_path / "frame_probe.json"
    path.write_text(json.dumps(recipe))
    return str(path)


def test_window_variants_hand_the_policy_different_frames(tmp_path):
    """Each row of the windows preset gives the policy its own event frame for the same step, and
    its results row says which frame that was."""
    import numpy as np

    from evla_sim.events import EventFrameSpec

    preset = get_preset("windows")
    jobs = [
        j
        for j in plan_jobs(preset, [probe_recipe(tmp_path)], configs=[0], env_kwargs={**SMALL, "max_episode_steps": 40})
        if j.condition == preset.conditions[0]
    ]
    assert len(jobs) == 6
    rows = collect("inprocess", jobs)
    assert all(r["status"] == "ok" and r["steps"] == 40 for r in rows.values())
    for job in jobs:
        want = EventFrameSpec().replace(**job.variant.event_frame).resolve(bayer=True)
        assert rows[job.key]["event_frame"] == want.to_dict()
    frames = [np.load(f)["frames"] for f in sorted((tmp_path / "frames").glob("*.npz"))]
    assert len(frames) == 6 and all(f.shape == (40, 64, 86, 3) for f in frames)
    last = [f[-1].tobytes() for f in frames]
    assert len(set(last)) == 6  # six different frames at the same step of the same episode


def test_a_policy_that_reads_no_events_is_noted_not_silently_repeated(tmp_path):
    preset = Preset(
        "two-windows",
        "two window variants",
        (Condition("200 lux", 200.0),),
        variants=get_preset("windows").variants[:2],
    )
    result = run_sweep(
        preset,
        ["scripted_expert"],
        tmp_path / "run",
        configs=[0],
        env_kwargs={**SMALL, "max_episode_steps": 3},
        executor="inprocess",
        progress=False,
    )
    assert all(r["event_frame"] is None for r in result["records"])
    assert any("scripted_expert reads no event frame" in n for n in result["notes"])


def test_a_preset_can_be_cut_to_some_lux_levels():
    smoke = get_preset("smoke")
    assert [c.lux for c in smoke.with_lux([20.0]).conditions] == [20.0]
    assert smoke.with_lux([20.0, 200.0]).conditions == smoke.conditions  # the preset's order
    with pytest.raises(ValueError, match="preset 'smoke' has no condition at 30 lux; its levels: 200, 20"):
        smoke.with_lux([30.0])


def test_a_sweep_runs_one_episode_of_every_cell_before_a_second_of_any():
    """So a sweep stopped after k rounds holds every cell with the same k episodes."""
    jobs = plan_jobs(TINY, ["scripted_expert", "image_only"], configs=[0, 1, 2], seeds=[0, 1])
    order = execution_order(jobs)
    assert sorted(j.key for j in order) == sorted(j.key for j in jobs)  # a permutation
    cells = {(j.policy, j.condition.label) for j in jobs}
    assert len(cells) == 4 and len(jobs) == 24
    for k in range(6):  # round k: the k-th (config, seed) of each cell, cells in table order
        round_k = order[4 * k : 4 * (k + 1)]
        assert {(j.policy, j.condition.label) for j in round_k} == cells
        assert {(j.config, j.seed) for j in round_k} == {(k // 2, k % 2)}
    assert [(j.policy, j.condition.label) for j in order[:4]] == [
        (j.policy, j.condition.label) for j in jobs if (j.config, j.seed) == (0, 0)
    ]


def test_killing_a_sweep_ends_its_pool_workers(tmp_path):
    """SIGKILL to a pool sweep: its spawn workers notice their parent is gone and exit, instead
    of running their episodes to the end as orphans."""
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import os, sys\n"
        "from concurrent.futures import ProcessPoolExecutor\n"
        "import multiprocessing\n"
        "from evla_sim.bench.sweeps.sweep import init_worker\n"
        "pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'), initializer=init_worker,"
        " initargs=(1,))\n"
        "print(pool.submit(os.getpid).result(), flush=True)\n"
        "pool.submit(__import__('time').sleep, 600)\n"
        "__import__('time').sleep(600)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            break
        try:
            with open(f"/proc/{worker}/stat") as f:  # a zombie has exited; its reaper may be slow
                if f.read().split(") ")[1].startswith("Z"):
                    break
        except FileNotFoundError:
            break
        time.sleep(0.2)
    else:
        os.kill(worker, signal.SIGKILL)
        raise AssertionError(f"pool worker {worker} outlived its killed parent by 20 s")


def test_a_learned_policys_episode_runs_on_one_torch_thread_whatever_the_workers():
    """With OMP_NUM_THREADS = cpus // workers the adapter's episodes differed between --workers
    1 and 2 (torch sums in a thread-dependent order; the closed loop amplifies it)."""
    import torch

    from evla_sim.bench.sweeps.sweep import POLICY_THREADS

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        (job,) = plan_jobs(TINY, ["adapter"], configs=[0], env_kwargs={**SMALL, "max_episode_steps": 3})[:1]
        record = run_job(job)
        assert record["status"] == "ok" and record["steps"] == 3
        assert torch.get_num_threads() == POLICY_THREADS == 1
    finally:
        torch.set_num_threads(before)


def test_a_sensor_variant_reaches_the_env_over_the_sweeps_own_overrides_and_a_bad_one_is_named():
    from evla_sim.bench.paper.evaluations import SENSITIVITY
    from evla_sim.bench.sweeps.presets import Variant

    base = {"sensor_overrides": {"dvs": {"leak_rate_hz": 0.05, "threshold_on": 0.3}}}
    jobs = plan_jobs(SENSITIVITY, ["image_only"], configs=[0], env_kwargs=base)
    by_variant = {j.variant.label: j.full_env_kwargs["sensor_overrides"] for j in jobs}
    assert by_variant["DVS threshold x0.8"]["dvs"] == {
        "leak_rate_hz": 0.05,
        "threshold_on": 0.16,
        "threshold_off": 0.16,
    }
    assert by_variant["APS black level +50 %"] == {
        "dvs": base["sensor_overrides"]["dvs"],
        "aps": {"black_level_dn": 60.0},
    }
    assert base["sensor_overrides"]["dvs"]["threshold_on"] == 0.3  # the sweep's own dict is not changed
    assert "sensor" not in plan_jobs(TINY, ["scripted_expert"], configs=[0])[0].to_dict()["variant"]
    with pytest.raises(ValueError, match="unknown DvsConfig field"):
        Variant("bad", sensor={"dvs": {"treshold_on": 0.1}})
    with pytest.raises(ValueError, match="threshold_on"):
        Variant("bad", sensor={"dvs": {"threshold_on": -1.0}})
