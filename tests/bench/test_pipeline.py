"""evla-bench pipeline on a tiny study (tests/bench/pipeline_study.py), with real recording,
training and sweeps: a SIGKILLed pipeline keeps its lock while its child runs and resumes
afterwards; a finished pipeline skips every stage; a changed input reruns that stage and the
ones after it, moving the old output aside; the sim-vs-paper tables and their arithmetic."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from evla_sim.bench.paper import paper_comparison
from evla_sim.bench.paper.evaluations import BLUR, LOWLIGHT
from evla_sim.bench.paper.pipeline import Pipeline, PipelineError
from evla_sim.bench.paper.stamps import STAMP, Layout, last_step, locked, read_stamp, write_stamp
from evla_sim.bench.sweeps.presets import GENERAL_PRESETS
from tests.bench.pipeline_study import TINY_STUDY, with_steps

SMOKE = GENERAL_PRESETS["smoke"]

REPO = Path(__file__).resolve().parents[2]


def _kill_children_of(root: Path) -> int:
    """SIGKILL the processes whose command line names ``root`` (the orphaned recorder)."""
    killed = 0
    for proc in psutil.process_iter(["cmdline"]):
        if proc.pid != os.getpid() and str(root) in " ".join(proc.info["cmdline"] or []):
            proc.kill()
            killed += 1
    return killed


@pytest.mark.slow
def test_the_pipeline_resumes_after_a_kill_skips_what_is_done_and_reruns_what_changed(tmp_path):
    root = tmp_path / "study"
    layout = Layout(root)
    parent = subprocess.Popen(
        [sys.executable, "-m", "tests.bench.pipeline_study", str(root), "record"],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    episodes = layout.dataset("tiny_demos") / "meta" / "evla_sim" / "episodes.jsonl"
    deadline = time.monotonic() + 300
    while not (episodes.is_file() and episodes.read_text().strip()) and time.monotonic() < deadline:
        time.sleep(0.5)  # until the recorder has saved its first episode
    assert episodes.is_file(), "the recorder never saved an episode"
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    with pytest.raises(PipelineError, match="another evla-bench pipeline"), locked(layout):
        pass  # the orphaned recorder still holds the lock
    assert _kill_children_of(root) >= 1
    deadline = time.monotonic() + 60
    while True:  # the killed recorder's processes let go of the lock (slower on a loaded machine)
        try:
            with locked(layout):
                break
        except PipelineError:
            assert time.monotonic() < deadline, "the killed recorder never released the lock"
            time.sleep(0.5)
    pipeline = Pipeline(root, TINY_STUDY, progress=False)
    assert pipeline.dataset_status(TINY_STUDY.datasets[0]) == "partial"

    pipeline.run(jobs=1, workers=1)  # resumes the recording, trains, evaluates
    assert [r["status"] for r in pipeline.status()] == ["done", "done", "done"]
    journal = [json.loads(line) for line in episodes.read_text().splitlines()]
    assert sum(r["status"] == "ok" for r in journal) == 2
    recipe = json.loads(layout.recipe("tiny_image").read_text())
    assert recipe["checkpoint"] == "checkpoints/tiny_image" and recipe["event_frame"] is None
    exported = read_stamp(layout.checkpoint("tiny_image") / STAMP)
    assert exported["complete"] and exported["seconds"] > 0
    results = json.loads((layout.results("tiny_eval") / "results.json").read_text())
    assert results["episodes"] == 2 and results["failed"] == 0
    assert {r["job"]["policy"] for r in results["records"]} == {"tiny_image", "scripted_expert"}
    assert all(r["steps"] <= 30 for r in results["records"])  # the plan's time limit

    stamps = {p: p.stat().st_mtime_ns for p in root.rglob(STAMP)}
    assert pipeline.record() == [] and pipeline.train() == [] and pipeline.evaluate(workers=1) == []
    assert {p: p.stat().st_mtime_ns for p in root.rglob(STAMP)} == stamps  # nothing ran

    # a killed training leaves an incomplete run stamp: the next run resumes from its checkpoint
    run_stamp = read_stamp(layout.run("tiny_image") / STAMP)
    write_stamp(layout.run("tiny_image") / STAMP, "train", "tiny_image", run_stamp["inputs"], False, 1.0)
    (layout.checkpoint("tiny_image") / STAMP).unlink()
    assert pipeline.policy_status(TINY_STUDY.policies[0]) == "partial"
    assert pipeline.train(jobs=1) == ["train tiny_image"]
    commands = [
        line for line in (layout.logs / "train-tiny_image.log").read_text().splitlines() if line.startswith("# ")
    ]
    assert len(commands) == 2 and "--resume" in commands[1] and "--resume" not in commands[0]
    assert pipeline.policy_status(TINY_STUDY.policies[0]) == "done"

    # a finished run whose export went missing is exported again from its last checkpoint
    model = layout.checkpoint("tiny_image") / "model.safetensors"
    weights = model.read_bytes()
    shutil.rmtree(layout.checkpoint("tiny_image"))
    assert pipeline.policy_status(TINY_STUDY.policies[0]) == "partial"
    assert pipeline.train(jobs=1) == ["train tiny_image"]
    assert pipeline.policy_status(TINY_STUDY.policies[0]) == "done" and model.read_bytes() == weights
    log = (layout.logs / "train-tiny_image.log").read_text().splitlines()
    assert "--resume" in [line for line in log if line.startswith("# ")][-1]
    assert last_step(layout.run("tiny_image") / "loss.csv") == TINY_STUDY.policies[0].steps  # no step trained

    changed = Pipeline(root, with_steps(6), progress=False)  # a changed plan: train and evaluate again
    assert [r["status"] for r in changed.status()] == ["done", "stale", "stale"]
    changed.run(stages=("train", "evaluate"), jobs=1, workers=1)
    assert [r["status"] for r in changed.status()] == ["done", "done", "done"]
    rescored = json.loads((layout.results("tiny_eval") / "results.json").read_text())
    assert rescored["episodes"] == 2 and rescored["episodes_this_invocation"] == 1  # only the retrained policy's

    def expert_episode(summary):
        return [r for r in summary["records"] if r["job"]["policy"] == "scripted_expert"]

    assert expert_episode(rescored) == expert_episode(results)  # kept as it was (its wall time, its pid)
    assert json.loads((layout.checkpoint("tiny_image") / "training.json").read_text())["steps"] == 6
    moved = sorted(p.name for p in layout.stale.iterdir())
    assert any(m.startswith("train-tiny_image-") for m in moved) and any(
        m.startswith("results-tiny_eval-") for m in moved
    )

    # only how the checkpoint executes changed: the recipe is rewritten, the training stands
    replanned = Pipeline(root, with_steps(6, execution={"n_action_steps": 2}), progress=False)
    assert [r["status"] for r in replanned.status()] == ["done", "done", "stale"]
    assert replanned.train() == []
    assert json.loads(layout.recipe("tiny_image").read_text())["options"] == {"n_action_steps": 2}


def test_the_pipeline_names_unknown_stages_and_names(tmp_path):
    pipeline = Pipeline(tmp_path, TINY_STUDY, progress=False)
    with pytest.raises(ValueError, match="nonsense"):
        pipeline.run(only=["nonsense"])
    with pytest.raises(ValueError, match="unknown stage"):
        pipeline.run(stages=("cook",))
    with pytest.raises(PipelineError, match="not recorded yet"):
        pipeline.train()


def test_a_sweep_with_failed_episodes_stays_partial_and_its_resume_retries_them(tmp_path):
    """A failed episode would count as 0 in the tables, so the evaluation is not stamped done,
    the pipeline says so, and the next run retries exactly the failed episodes."""
    from evla_sim.bench.paper import study
    from evla_sim.records import ResultsFile

    flag = tmp_path / "fail"
    flag.touch()
    (tmp_path / "policies").mkdir()
    recipe = {
        "name": "flaky", "kind": "entry_point", "description": "fails while a file exists", "event_frame": None,
        "checkpoint": None, "entry_point": "tests.bench.probe_policy:make_flaky", "options": {"fail_if": str(flag)},
    }  # fmt: skip
    (tmp_path / "policies" / "flaky.json").write_text(json.dumps(recipe))
    plan = study.EvaluationPlan("flaky_eval", SMOKE, ("flaky",), seeds=(0,), lux=(200.0,), configs=(0, 1))
    pipeline = Pipeline(tmp_path, study.Study((), (), (plan,)), progress=False)
    pipeline._use_recipes_here()
    with pytest.raises(PipelineError, match="flaky_eval: 2 of 2 episodes failed .* stays partial"):
        pipeline.evaluate(workers=1)
    assert pipeline.evaluation_status(plan) == "partial"
    results = ResultsFile(tmp_path / "benchmarks" / "results" / "flaky_eval" / "results.jsonl")
    assert [r["status"] for r in results.load().values()] == ["failed", "failed"]

    flag.unlink()
    assert pipeline.evaluate(workers=1) == ["flaky_eval"]
    assert pipeline.evaluation_status(plan) == "done"
    records = results.load()
    assert len(records) == 2 and all(r["status"] == "ok" and r["is_success"] for r in records.values())


def test_the_tables_stage_reports_an_unfinished_sweep_as_partial(tmp_path):
    """An interrupted sweep's episodes so far reach its results.json (marked partial, the
    remaining episodes not invented) and the sim-vs-paper tables (marked partial); the stamp
    stays partial, so the next evaluate finishes the sweep."""
    from evla_sim.bench.paper import study
    from evla_sim.records import ResultsFile

    (tmp_path / "policies").mkdir()
    recipe = {
        "name": "still", "kind": "entry_point", "description": "holds the arm", "event_frame": None,
        "checkpoint": None, "entry_point": "tests.bench.probe_policy:make_still", "options": {},
    }  # fmt: skip
    (tmp_path / "policies" / "still.json").write_text(json.dumps(recipe))
    plan = study.EvaluationPlan(
        "lowlight", SMOKE, ("still",), seeds=(0,), lux=(200.0,), configs=(0, 1), max_episode_steps=3
    )
    pipeline = Pipeline(tmp_path, study.Study((), (), (plan,)), progress=False)
    pipeline._use_recipes_here()
    assert pipeline.evaluate(workers=1) == ["lowlight"]
    folder = tmp_path / "benchmarks" / "results" / "lowlight"
    lines = (folder / "results.jsonl").read_text().splitlines()
    (folder / "results.jsonl").write_text(lines[0] + "\n")  # as if killed after one episode
    stamp = read_stamp(folder / STAMP)
    write_stamp(folder / STAMP, "evaluate", "lowlight", stamp["inputs"], False, 1.0)
    assert pipeline.evaluation_status(plan) == "partial"

    written = pipeline.tables()
    assert folder / "results.json" in written
    results = json.loads((folder / "results.json").read_text())
    assert results["partial"] and results["episodes"] == 1 and results["episodes_planned"] == 2
    assert [r["key"] for r in results["records"]] == [json.loads(lines[0])["key"]]
    assert (folder / "table.txt").read_text().startswith("partial: 1 of 2 planned episodes")
    markdown = (tmp_path / "benchmarks" / "results" / "paper_comparison.md").read_text()
    assert "**Partial:** 1 of the 2 planned episodes" in markdown
    assert pipeline.evaluation_status(plan) == "partial"
    assert pipeline.evaluate(workers=1) == ["lowlight"]  # the resume runs only the missing episode
    assert len(ResultsFile(folder / "results.jsonl").load()) == 2
    assert not json.loads((folder / "results.json").read_text())["partial"]

    changed = Pipeline(tmp_path, study.Study((), (), (dataclasses.replace(plan, configs=(0,)),)), progress=False)
    assert changed.evaluation_status(changed.study.evaluations[0]) == "stale"
    changed.tables()  # a changed plan: the table is the earlier plan's, and says so
    assert (
        "**Stale:** a policy or the plan of this sweep changed" in (folder.parent / "paper_comparison.md").read_text()
    )
    assert json.loads((folder.parent / "paper_comparison.json").read_text())["lowlight"]["stale"]


def test_an_interrupted_sweep_keeps_its_time_in_the_partial_stamp(tmp_path, monkeypatch):
    """Ctrl-C during a sweep leaves the stamp partial with the seconds that run spent, so the
    stage time the pipeline reports adds up over the runs that finish a sweep."""
    from evla_sim.bench.paper import study
    from evla_sim.bench.sweeps import run_sweep

    def interrupted(*args, **kwargs):
        time.sleep(0.2)
        raise KeyboardInterrupt

    monkeypatch.setattr(run_sweep.Sweep, "run", interrupted)
    plan = study.EvaluationPlan("lowlight", SMOKE, ("scripted_expert",), seeds=(0,), lux=(200.0,), configs=(0,))
    pipeline = Pipeline(tmp_path, study.Study((), (), (plan,)), progress=False)
    folder = tmp_path / "benchmarks" / "results" / "lowlight"
    for run in (1, 2):
        with pytest.raises(KeyboardInterrupt):
            pipeline.evaluate(workers=1)
        stamp = read_stamp(folder / STAMP)
        assert not stamp["complete"] and stamp["seconds"] >= 0.2 * run
        (folder / "results.jsonl").touch()  # as if an episode had been saved: the next run resumes
        assert pipeline.evaluation_status(plan) == "partial"


def test_the_paper_study_names_known_presets_variants_and_policies(tmp_path):
    from evla_sim.bench.paper import study

    pipeline = Pipeline(tmp_path, progress=False)
    trained = {p.name for p in study.POLICIES}
    for plan in study.EVALUATIONS:
        preset = pipeline.preset(plan)  # raises on a variant or level the preset lacks
        assert preset.conditions and all(p in trained or p == "scripted_expert" for p in plan.policies)
        assert set(paper_comparison.PAPER[plan.name]["rows"]) >= {
            p if len(preset.variants) == 1 else f"{p} / {v.label}" for p in plan.policies for v in preset.variants
        }
    for plan in study.POLICIES:
        assert all(study.PAPER_STUDY.dataset(d) for d in plan.datasets)


def test_every_study_adapter_is_made_by_the_one_recipe_and_reads_its_own_event_frame():
    """Each adapter of the plan builds a valid config and trains by the same progressive schedule
    with the gated fusion (Event stage from an image-only policy, then the Joint stage from it);
    the Tab. 4 and Tab. S4 ones differ from ``adapter`` only in the event frame they read, the
    200-lux one only in its dark frames' range."""
    from evla_sim.bench.paper import study
    from evla_sim.events import EventFrameSpec
    from evla_sim.policies.evla import EvlaConfig

    plans = study.PAPER_STUDY
    joints = [p for p in study.POLICIES if p.fusion == "adapter" and not p.name.endswith("_events")]
    assert len(joints) == 4 + len(study.REPRESENTATIONS) + len(study.WINDOWS)
    for joint in joints:
        events = plans.policy(joint.init_from)
        assert events.name == f"{joint.name}_events" and plans.policy(events.init_from).fusion == "image"
        for plan in (events, joint):
            EvlaConfig(fusion=plan.fusion, **plan.config)  # raises on a bad field
            assert plan.steps == study.STAGE_STEPS and study.ADAPTER_GATE.items() <= plan.config.items()
    base = plans.policy("adapter").config
    for name, frame, _ in study.WINDOWS + study.REPRESENTATIONS:
        config = plans.policy(f"adapter_{name}").config
        assert {k: v for k, v in config.items() if k != "event_frame"} == base
        read = EventFrameSpec.from_dict(EvlaConfig(fusion="adapter", **config).event_frame)
        assert all(getattr(read, key) == value for key, value in frame.items())
    assert plans.policy("adapter_200lux").config == {**base, **study.BRIGHT_DARK_LUX}
    assert EvlaConfig(fusion="adapter", **base).dark_dropout_lux == [2.0, 25.0]  # the mix keeps the default


def test_the_multitask_policy_is_the_per_task_recipe_conditioned_on_each_envs_instruction_at_equal_cost():
    """Tab. S5's multi-task image-only policy: the per-task image-only recipe plus ``tasks``, the
    instructions the Sorting and Stacking envs give, trained on both tasks' datasets for the steps
    of both per-task policies; each task's sweep compares it with that task's own."""
    import gymnasium as gym

    from evla_sim.bench.paper import study
    from evla_sim.policies.evla import EvlaConfig

    plans = study.PAPER_STUDY
    multitask = plans.policy(study.MULTITASK)
    per_task = [plans.policy(f"image_only_{short}") for short, _, _ in study.TASK_MIXES.values()]
    assert {k: v for k, v in multitask.config.items() if k != "tasks"} == per_task[0].config == per_task[1].config
    assert multitask.steps == sum(p.steps for p in per_task)
    assert sorted(multitask.datasets) == sorted(d for p in per_task for d in p.datasets)
    instructions = []
    for task in study.TASK_MIXES:
        env = gym.make(task, width=86, height=64)
        try:
            env.reset(seed=0, options={"config": 0})
            instructions.append(env.unwrapped.task)
        finally:
            env.close()
    assert EvlaConfig(fusion="image", **multitask.config).tasks == instructions
    for short, _, _ in study.TASK_MIXES.values():
        sweep = next(e for e in study.EVALUATIONS if e.name == short)
        assert study.MULTITASK in sweep.policies
        assert (study.MULTITASK, f"image_only_{short}") in sweep.paper.comparisons


def test_below_half_interpolates_between_the_bracketing_levels():
    assert paper_comparison.below_half({75: 100, 40: 80, 35: 70, 30: 35, 25: 0})["between"] == [35, 30]
    assert np.isclose(paper_comparison.below_half({75: 100, 40: 80, 35: 70, 30: 30})["level"], 32.5)
    assert paper_comparison.below_half({75: 40})["note"] == "below 50 % already at 75 lux"
    assert paper_comparison.below_half({75: 100, 20: 90})["level"] is None


def test_below_half_goes_to_longer_exposures_for_the_blur_table():
    """Tab. 3's axis is exposure: harsher is longer, so the curve is read from 100 ms up (the
    paper's image-only Pick-Place row falls below 50 % between 200 and 300 ms)."""
    paper = paper_comparison.PAPER["blur"]
    assert paper["unit"] == "ms" and paper["levels"] == (100, 200, 300, 400, 500, 1000)
    curve = dict(zip(paper["levels"], paper["rows"]["image_only"][1]))
    half = paper_comparison.below_half(curve, "ms")
    assert half["between"] == [200, 300] and np.isclose(half["level"], 200 + 35 / 45 * 100)
    assert half["note"].endswith("ms (between 200 and 300)")


def test_the_blur_table_keys_the_sweep_by_exposure_not_lux(tmp_path):
    """The blur preset's conditions lower the lux as the exposure grows; the comparison reads
    each episode's exposure, so its columns are the paper's 100 .. 1000 ms."""
    from dataclasses import asdict

    records = []
    for condition in BLUR.conditions:
        job = {"policy": "adapter", "variant": {"label": ""}, "condition": asdict(condition)}
        records.append({"job": job, "is_success": condition.exposure_s <= 0.3, "status": "ok", "score": 1.0})
    (tmp_path / "blur").mkdir()
    (tmp_path / "blur" / "results.json").write_text(json.dumps({"records": records, "context": {}}))
    table = paper_comparison.compare(tmp_path)["blur"]
    adapter = next(row for row in table["rows"] if row["row"] == "adapter")
    assert list(adapter["sim"]) == ["100", "200", "300", "400", "500", "1000"]
    assert adapter["sim"]["300"]["successes"] == 1 and adapter["sim"]["400"]["successes"] == 0
    assert adapter["sim_below_half"]["between"] == [300, 400]
    assert "| method | | 100 ms | 200 ms | 300 ms | 400 ms | 500 ms | 1000 ms | < 50 % |" in (
        paper_comparison.to_markdown({"blur": table})
    )


def test_a_paper_row_must_give_one_value_per_level():
    from evla_sim.bench.paper.evaluations import PaperTable

    with pytest.raises(ValueError, match="row 'a' has 2 values for 3 levels"):
        PaperTable("t", (75, 40, 20), {"a": ("A", (1, 2))})
    with pytest.raises(ValueError, match="unknown unit 'kelvin'"):
        PaperTable("t", (75,), {}, unit="kelvin")


def test_measured_cells_count_failed_episodes_as_unsuccessful():
    def rec(lux, success, status="ok", score=1.0):
        job = {"policy": "adapter", "variant": {"label": ""}, "condition": {"lux": lux}}
        return {"job": job, "is_success": success, "status": status, "score": score}

    records = [rec(20, True), rec(20, False, score=0.5), rec(20, False, status="failed", score=None), rec(75, True)]
    cells = paper_comparison.measured_cells({"records": records})["adapter"]
    assert cells[20.0]["n"] == 3 and cells[20.0]["successes"] == 1 and cells[20.0]["partial_pct"] == 50.0
    assert cells[20.0]["ci95_pct"][0] < 33.4 < cells[20.0]["ci95_pct"][1] and cells[75.0]["success_pct"] == 100


def test_the_representations_table_takes_the_count_row_from_the_lowlight_sweep(tmp_path):
    def results(policy, wins):
        job = {"policy": policy, "variant": {"label": ""}, "condition": {"lux": 20.0}}
        records = [{"job": job, "is_success": i < wins, "status": "ok", "score": 1.0} for i in range(4)]
        return {"records": records, "context": {"git_commit": "abc"}, "episodes": 4}

    for folder, policy, wins in (("lowlight", "adapter", 3), ("representations", "adapter_voxel_grid", 1)):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "results.json").write_text(json.dumps(results(policy, wins)))
    table = paper_comparison.compare(tmp_path)["representations"]
    rows = {row["row"]: row for row in table["rows"]}
    assert rows["adapter"]["sim"]["20"]["successes"] == 3 and rows["adapter_voxel_grid"]["sim"]["20"]["successes"] == 1
    assert (
        rows["adapter_time_surface"]["sim"] == {}
        and "row adapter from benchmarks/results/lowlight/" in table["results"]
    )
    assert "| adapter | sim | - | - | - | - | - | 75 [30-95] (100) n=4 |" in paper_comparison.to_markdown({"r": table})


def test_children_start_after_the_children_they_wait_for_and_are_skipped_when_those_fail(tmp_path):
    from evla_sim.bench.paper.pipeline_processes import Child, run_children

    finished = []

    def child(name, code="", after=()):
        argv = [
            sys.executable,
            "-c",
            f"import time; open({str(tmp_path / name)!r}, 'w').write(str(time.time())); {code}",
        ]
        return Child(name, argv, tmp_path / f"{name}.log", dict(os.environ), lambda s: finished.append(name), after)

    run_children([child("a"), child("b", after=("a",)), child("c")], jobs=2, progress=False)
    assert sorted(finished) == ["a", "b", "c"]
    assert float((tmp_path / "b").read_text()) >= float((tmp_path / "a").read_text())  # b started after a ended

    finished.clear()
    with pytest.raises(PipelineError) as err:
        run_children([child("x", "raise SystemExit(3)"), child("y", after=("x",)), child("z")], jobs=1, progress=False)
    assert "x exited with 3" in str(err.value) and "y skipped: x failed" in str(err.value)
    assert finished == ["z"] and not (tmp_path / "y").exists()


def test_a_warm_started_policy_trains_after_its_source_and_retrains_when_the_source_changes(tmp_path):
    from evla_sim.bench.paper import study
    from tests.bench.pipeline_study import DATASET, POLICY

    follower = dataclasses.replace(POLICY, name="tiny_follower", steps=2, init_from=POLICY.name)
    plan = dataclasses.replace(TINY_STUDY, policies=(POLICY, follower))
    pipeline = Pipeline(tmp_path, plan, progress=False)
    write_stamp(Layout(tmp_path).dataset_stamp(DATASET.name), "record", DATASET.name, {}, True, 0.0)
    pipeline.dataset_status = lambda _plan: "done"  # the recording itself is another test's
    children = {c.name: c for c in pipeline._train_children(None, 1, {})}
    assert children["train tiny_follower"].after == ("train tiny_image",)
    argv = children["train tiny_follower"].argv
    assert argv[argv.index("--init-from") + 1] == str(Layout(tmp_path).checkpoint(POLICY.name))
    with pytest.raises(PipelineError, match="starts from tiny_image, not trained yet"):
        pipeline._train_children(["tiny_follower"], 1, {})
    changed = dataclasses.replace(plan, policies=(dataclasses.replace(POLICY, steps=5), follower))
    assert Pipeline(tmp_path, changed).policy_inputs(follower) != pipeline.policy_inputs(follower)
    assert "init_from" not in POLICY.training_dict()  # plans without a warm start keep their hashes
    with pytest.raises(ValueError, match="init_from 'tiny_image' must name a policy listed before it"):
        study.Study((DATASET,), (follower, POLICY), ())


def test_a_stage_that_only_warm_starts_another_is_not_committed_and_not_retrained_once_its_follower_is_done(
    tmp_path,
):
    from tests.bench.pipeline_study import EVALUATION, POLICY

    stage = dataclasses.replace(POLICY, name="tiny_stage", steps=2, init_from=POLICY.name)
    final = dataclasses.replace(POLICY, name="tiny_final", steps=2, init_from="tiny_stage")
    evaluation = dataclasses.replace(EVALUATION, policies=(POLICY.name, "tiny_final"))
    plan = dataclasses.replace(TINY_STUDY, policies=(POLICY, stage, final), evaluations=(evaluation,))
    assert [plan.intermediate(p) for p in ("tiny_image", "tiny_stage", "tiny_final")] == [False, True, False]
    pipeline = Pipeline(tmp_path, plan, progress=False)
    pipeline.dataset_status = lambda _plan: "done"  # the recording itself is another test's
    L, stages = Layout(tmp_path), tmp_path / "runs" / "stages"
    assert pipeline.checkpoint("tiny_stage") == stages / "checkpoints" / "tiny_stage"
    assert pipeline.recipe("tiny_stage") == stages / "tiny_stage.json"
    assert (
        pipeline.checkpoint("tiny_final")
        == L.checkpoint("tiny_final")
        == tmp_path / "policies" / "checkpoints" / "tiny_final"
    )

    children = {c.name: c for c in pipeline._train_children(None, 1, {})}
    assert set(children) == {"train tiny_image", "train tiny_stage", "train tiny_final"}
    argv = children["train tiny_stage"].argv
    assert argv[argv.index("--export") + 1] == str(stages / "checkpoints" / "tiny_stage")
    argv = children["train tiny_final"].argv
    assert argv[argv.index("--init-from") + 1] == str(stages / "checkpoints" / "tiny_stage")
    assert children["train tiny_final"].after == ("train tiny_stage",)

    for done in (POLICY, final):  # a fresh clone: the committed policies, no stage
        write_stamp(L.checkpoint(done.name) / STAMP, "train", done.name, pipeline.policy_inputs(done), True, 0.0)
        L.recipe(done.name).write_text(json.dumps({"options": {}}))
    assert [p.name for p in pipeline.to_train()] == []
    assert pipeline._train_children(None, 1, {}) == []
    assert pipeline._record_children(None, 1, needed_only=True) == []  # its data need not be recorded either
    rows = {r["name"]: r["status"] for r in pipeline.status() if r["stage"] == "train"}
    assert rows == {"tiny_image": "done", "tiny_stage": "not needed", "tiny_final": "done"}
    assert [c.name for c in pipeline._train_children(["tiny_stage"], 1, {})] == ["train tiny_stage"]  # when asked

    changed = dataclasses.replace(plan, policies=(POLICY, stage, dataclasses.replace(final, steps=3)))
    again = Pipeline(tmp_path, changed, progress=False)
    again.dataset_status = lambda _plan: "done"
    assert [p.name for p in again.to_train()] == ["tiny_stage", "tiny_final"]  # the follower needs its stage again


def test_an_evaluation_cuts_its_presets_tasks_and_names_one_the_preset_lacks(tmp_path):
    """Tab. 3 runs the blur preset's Pick-Place only (the study has no Sorting policies yet);
    a task the preset does not hold is refused by name."""
    from evla_sim.bench.paper import study

    pipeline = Pipeline(tmp_path, progress=False)
    blur = study.PAPER_STUDY.evaluation("blur")
    assert pipeline.preset(blur).tasks == ("EVLA/PickPlace-v0",)
    assert "tasks" in blur.to_dict() and "tasks" not in study.PAPER_STUDY.evaluation("lowlight").to_dict()
    wrong = study.EvaluationPlan("x", LOWLIGHT, ("image_only",), tasks=("EVLA/Sorting-v0",))
    with pytest.raises(ValueError, match=r"preset 'lowlight' has no task \['EVLA/Sorting-v0'\]"):
        pipeline.preset(wrong)


def test_the_break_point_interval_brackets_the_point_and_says_where_it_is_open():
    """A curve that drops from all to none between two levels breaks at their midpoint in every
    redrawn curve; a noisy one gives an interval around its point estimate; a curve that stays
    high gives an interval open past the harshest level. Exposure curves run the other way."""

    def cells(curve, n=20):
        return {lv: {"n": n, "successes": wins} for lv, wins in curve.items()}

    sharp = paper_comparison.below_half_interval(cells({75: 20, 40: 20, 30: 0, 20: 0}))
    assert sharp == {"range": [35.0, 35.0], "note": "95 %: 35 lux"}
    noisy = cells({75: 19, 40: 15, 35: 11, 30: 6, 25: 2})
    point = paper_comparison.below_half({lv: 100 * c["successes"] / 20 for lv, c in noisy.items()})["level"]
    high, low = paper_comparison.below_half_interval(noisy)["range"]
    assert 25 <= low < point < high <= 75
    assert paper_comparison.below_half_interval(noisy) == paper_comparison.below_half_interval(noisy)  # seeded
    edge = paper_comparison.below_half_interval(cells({75: 20, 40: 16, 20: 11}))  # 55 % at 20 lux
    assert 20 < edge["range"][0] < 40 and edge["range"][1] is None and edge["note"].endswith("to past 20 lux")
    never = paper_comparison.below_half_interval(cells({75: 20, 40: 20, 20: 20}))
    assert never == {"range": [None, None], "note": "95 %: past 20 lux"}
    dark = paper_comparison.below_half_interval(cells({75: 0, 20: 0}))
    assert dark == {"range": [None, None], "note": "95 %: before 75 lux"}
    blur = paper_comparison.below_half_interval(cells({100: 20, 300: 20, 1000: 0}), "ms")
    assert blur["range"] == [650.0, 650.0] and blur["note"] == "95 %: 650 ms"
    assert paper_comparison.below_half_interval(cells({75: 3})) is None


def test_a_dataset_plan_passes_its_expert_and_noise_to_evla_record_and_defaults_keep_old_hashes(tmp_path):
    """The committed datasets' plans hash as before the expert and noise-correlation fields
    existed; a plan that sets them records with them (they reach evla-record's argv)."""
    from evla_sim.bench.paper import study

    plain = study.DatasetPlan("demos", (200.0,), 2)
    assert set(plain.to_dict()) == {"name", "lux", "episodes_per_lux", "recovery", "recovery_lux", "task", "seed"}
    dart = study.DatasetPlan(
        "dart", (200.0,), 2, action_noise_deg=2.0, action_noise_correlation_s=0.5, expert="markovian"
    )
    pipeline = Pipeline(tmp_path, study.Study((dart,), (), ()), progress=False)
    argv = pipeline._record_child(dart, "todo", None).argv
    joined = " ".join(argv)
    assert "--action-noise-deg 2 --action-noise-correlation-s 0.5 --expert markovian" in joined
    from evla_sim.data.cli import _parser

    args = _parser().parse_args(argv[3:])
    assert (args.expert, args.action_noise_deg, args.action_noise_correlation_s) == ("markovian", 2.0, 0.5)


def test_a_dataset_of_an_older_format_is_stale_and_recorded_again(tmp_path):
    """A finished dataset whose recording.json has an older evla-sim format is stale (the record
    stage moves it aside and records it again); of the current format it is done."""
    from evla_sim.bench.paper.stamps import dataset_inputs
    from evla_sim.data.metadata import FORMAT_VERSION, metadata_path
    from tests.bench.pipeline_study import DATASET

    pipeline = Pipeline(tmp_path, TINY_STUDY, progress=False)
    layout = pipeline.layout
    meta = metadata_path(layout.dataset(DATASET.name))
    meta.parent.mkdir(parents=True)
    write_stamp(layout.dataset_stamp(DATASET.name), "record", DATASET.name, dataset_inputs(DATASET), True, 1.0)
    for version, status in ((FORMAT_VERSION, "done"), (FORMAT_VERSION - 1, "stale")):
        meta.write_text(json.dumps({"format_version": version}))
        assert pipeline.dataset_status(DATASET) == status, version


def _dagger_study():
    """The tiny study plus a DAgger dataset driven by its policy, and a policy trained on both."""

    from evla_sim.bench.paper import study
    from tests.bench.pipeline_study import DATASET, POLICY

    dagger = study.DatasetPlan(
        "tiny_dagger", (200.0,), 1, seed=7, expert="markovian_settled", dagger_policy=POLICY.name, max_episode_steps=20
    )
    follower = dataclasses.replace(POLICY, name="tiny_follower", datasets=(DATASET.name, dagger.name))
    return study.Study((DATASET, dagger), (POLICY, follower), ()), dagger, follower


def test_a_dagger_dataset_records_after_its_policy_trains_and_again_when_that_policy_changes(tmp_path):
    """The DAgger recording waits for the training of the policy that drives it, passes it to
    evla-record, and hashes that policy's inputs; alone it is refused until that policy is
    trained; a plan naming an unknown policy, a policy that trains on its own DAgger data or the
    timed expert (no oracle) is refused by name."""
    from evla_sim.bench.paper import study
    from evla_sim.data.cli import _parser
    from tests.bench.pipeline_study import DATASET, POLICY

    plan, dagger, follower = _dagger_study()
    pipeline = Pipeline(tmp_path, plan, progress=False)
    children = {c.name: c for c in pipeline._record_and_train_children(None, None, 1)}
    assert set(children) == {"record tiny_demos", "record tiny_dagger", "train tiny_image", "train tiny_follower"}
    assert children["record tiny_dagger"].after == ("train tiny_image",)
    assert set(children["train tiny_follower"].after) == {"record tiny_demos", "record tiny_dagger"}
    argv = children["record tiny_dagger"].argv
    args = _parser().parse_args(argv[3:])
    assert (args.dagger_policy, args.max_episode_steps, args.expert) == ("tiny_image", 20, "markovian_settled")
    with pytest.raises(PipelineError, match="tiny_dagger is DAgger episodes driven by policy tiny_image, not trained"):
        pipeline.record(["tiny_dagger"], jobs=1)

    changed = dataclasses.replace(plan, policies=(dataclasses.replace(POLICY, steps=5), follower))
    assert Pipeline(tmp_path, changed).dataset_inputs(dagger) != pipeline.dataset_inputs(dagger)
    assert Pipeline(tmp_path, changed).policy_inputs(follower) != pipeline.policy_inputs(follower)
    assert not {"dagger_policy", "max_episode_steps"} & set(DATASET.to_dict())  # old plans keep their hashes

    with pytest.raises(ValueError, match="dagger_policy 'nobody' is no policy of the study"):
        study.Study((DATASET, dataclasses.replace(dagger, dagger_policy="nobody")), (POLICY,), ())
    own = dataclasses.replace(dagger, dagger_policy="tiny_follower")
    with pytest.raises(ValueError, match="its dagger_policy 'tiny_follower' trains on it"):
        study.Study((DATASET, own), (POLICY, follower), ())
    with pytest.raises(ValueError, match="needs a Markovian expert.*got expert='timed'"):
        dataclasses.replace(dagger, expert="timed")
    with pytest.raises(ValueError, match="max_episode_steps must be a whole number >= 1 or None; got 0"):
        dataclasses.replace(dagger, max_episode_steps=0)


@pytest.mark.slow
def test_the_pipeline_records_a_dagger_round_with_the_policy_it_just_trained(tmp_path):
    """record and train in one run: demonstrations, the policy on them, its DAgger episodes
    (evla-record finds its recipe in the checkout's policies/), the follower on both."""
    plan = _dagger_study()[0]
    pipeline = Pipeline(tmp_path, plan, progress=False)
    pipeline.run(stages=("record", "train"), jobs=1)
    assert [r["status"] for r in pipeline.status()] == ["done"] * 4
    layout = Layout(tmp_path)
    made = json.loads((layout.dataset("tiny_dagger") / "meta" / "evla_sim" / "episodes.jsonl").read_text())
    assert made["status"] == "ok" and "DAgger" in made["made_by"]["executed"]
    assert made["made_by"]["learner_recipe"]["name"] == "tiny_image"
    training = json.loads((layout.checkpoint("tiny_follower") / "training.json").read_text())
    assert [d["name"] for d in training["datasets"]] == ["tiny_demos", "tiny_dagger"]
