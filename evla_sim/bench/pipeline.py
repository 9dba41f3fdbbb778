"""``evla-bench pipeline``: the paper study (:mod:`evla_sim.bench.study`) as one resumable
pipeline, record -> train -> evaluate -> tables.

Outputs, under a root folder (run it in the source checkout to reuse the committed policies and
results; its ``policies/`` is put first on the recipe search path, ``EVLA_POLICY_PATH``):

* ``data/<dataset>/``: the recorded demonstrations (regenerated, never committed);
* ``runs/<policy>/``: a training run (checkpoints every 250 steps, loss.csv); the policy is
  exported to ``policies/checkpoints/<policy>/`` with its recipe ``policies/<policy>.json``
  (both committed);
* ``benchmarks/results/<evaluation>/``: a sweep's table, heatmap, CSV and JSON (committed);
* ``benchmarks/results/paper_comparison.md`` / ``.json``: the sim's tables beside the paper's.

Every output holds a stamp, ``pipeline.json`` (``data/<dataset>.pipeline.json`` for a dataset),
naming the hash of its inputs: the stage's plan fields, the hashes of the stages it reads, and
the code settings that change what it makes (:data:`DATA_VERSION`, the sensor's and the expert's
default settings, :data:`TRAIN_VERSION`, :data:`EVAL_VERSION`). A stage is

* ``done`` when its stamp is complete and the hash matches: it is skipped;
* ``partial`` when the stamp matches but is not complete: it resumes (``evla-record --resume``
  skips saved episodes, ``evla-train --resume`` continues from its newest checkpoint, a sweep
  skips finished episodes), so a kill loses at most one episode or one checkpoint interval;
* ``stale`` when the hash differs: the old output is moved to ``runs/stale/`` (nothing is
  deleted) and the stage runs again;
* ``todo`` otherwise.

Datasets are recorded only when a policy that is not done needs them, so a fresh clone with
the committed checkpoints goes straight to evaluation. Recording and training run as child
processes, ``jobs`` at a time (each with 1 torch thread when ``jobs`` > 1; a training starts
as soon as its datasets are recorded, beside the recordings still running), logging to
``runs/logs/``; children die with the pipeline (Linux ``PR_SET_PDEATHSIG``), and a lock file
(``runs/pipeline.lock``) refuses a second pipeline in the same checkout.
"""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from evla_sim.bench import study
from evla_sim.bench.pipeline_processes import Child, PipelineError, child_env, run_children
from evla_sim.records import ResultsFile, write_atomic

DATA_VERSION = 2
"""Bumped when the sim, the sensor or the scripted expert change what a recording holds
(2: the expert turns the wrist roll above the cube, in its ``align`` phase)."""

TRAIN_VERSION = 1
"""Bumped when the training code changes what a run with the same settings learns."""

EVAL_VERSION = 1
"""Bumped when the rollout or the scoring change what a sweep measures."""

STAMP = "pipeline.json"
STAGES = ("record", "train", "evaluate", "tables")
CHECKPOINT_EVERY = 250


@dataclass(frozen=True)
class Layout:
    """Where the pipeline's outputs live, under a source checkout ``root``."""

    root: Path

    def dataset(self, name: str) -> Path:
        return self.root / "data" / name

    def dataset_stamp(self, name: str) -> Path:
        return self.root / "data" / f"{name}.{STAMP}"

    def run(self, name: str) -> Path:
        return self.root / "runs" / name

    def checkpoint(self, name: str) -> Path:
        return self.root / "policies" / "checkpoints" / name

    def recipe(self, name: str) -> Path:
        return self.root / "policies" / f"{name}.json"

    def results(self, name: str) -> Path:
        return self.root / "benchmarks" / "results" / name

    @property
    def cache(self) -> Path:
        return self.root / "runs" / "cache"

    @property
    def logs(self) -> Path:
        return self.root / "runs" / "logs"

    @property
    def stale(self) -> Path:
        return self.root / "runs" / "stale"


def _digest(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def code_settings() -> dict:
    """The code-side settings a recording depends on: :data:`DATA_VERSION` and the default
    sensor and expert settings (their calibrated constants)."""
    from evla_sim.experts.params import ExpertParams
    from evla_sim.sensors.config import Davis346Config

    return {
        "data_version": DATA_VERSION,
        "sensor": dataclasses.asdict(Davis346Config()),
        "expert": dataclasses.asdict(ExpertParams()),
    }


def dataset_inputs(plan: study.DatasetPlan) -> dict:
    return {"plan": plan.to_dict(), "code": code_settings()}


# -- stamps -----------------------------------------------------------------------------------


def read_stamp(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def write_stamp(path: Path, stage: str, name: str, inputs: dict, complete: bool, seconds: float) -> dict:
    from evla_sim.provenance import git_commit

    stamp = {
        "stage": stage,
        "name": name,
        "hash": _digest(inputs),
        "complete": complete,
        "seconds": round(seconds, 1),
        "updated": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": git_commit(),
        "inputs": inputs,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(stamp, indent=1, sort_keys=True, default=str) + "\n").encode())
    return stamp


def status_of(stamp: dict | None, inputs: dict, output_exists: bool) -> str:
    """``done``, ``partial``, ``stale`` or ``todo`` (see the module docstring)."""
    if stamp is None:
        return "stale" if output_exists else "todo"
    if stamp.get("hash") != _digest(inputs):
        return "stale"
    return "done" if stamp.get("complete") else "partial"


def move_stale(layout: Layout, kind: str, name: str, paths: list[Path]) -> list[Path]:
    """Move the existing ``paths`` of a stale output to ``runs/stale/<kind>-<name>-<time>/``
    (renames on one file system: nothing is copied or deleted); returns the new paths."""
    existing = [p for p in paths if p.exists()]
    if not existing:
        return []
    target = layout.stale / f"{kind}-{name}-{time.strftime('%Y%m%dT%H%M%S')}"
    target.mkdir(parents=True, exist_ok=True)
    moved = []
    for p in existing:
        moved.append(target / p.name)
        os.replace(p, moved[-1])
    return moved


def _count_lines(path: Path, containing: str = "") -> int:
    """Lines of a text file that contain ``containing`` (0 when the file is missing)."""
    try:
        return sum(containing in line for line in path.read_text().splitlines() if line.strip())
    except FileNotFoundError:
        return 0


def _last_step(loss_csv: Path) -> int:
    """The last step logged in a run's loss.csv (0 when there is none)."""
    try:
        last = loss_csv.read_text().strip().splitlines()[-1]
        return int(last.split(",")[0])
    except (FileNotFoundError, IndexError, ValueError):
        return 0


# -- the pipeline -----------------------------------------------------------------------------


class Pipeline:
    """The stages of ``study`` (default: the paper study) in the source checkout ``root``."""

    def __init__(self, root: str | Path, plan: study.Study = study.PAPER_STUDY, progress: bool = True):
        self.layout = Layout(Path(root).resolve())
        self.study = plan
        self.progress = progress
        self._trained = {p.name for p in plan.policies}
        self._keep_fds: tuple[int, ...] = ()

    def say(self, text: str) -> None:
        if self.progress:
            print(f"evla-bench pipeline: {text}", flush=True)

    # inputs and statuses

    def policy_inputs(self, plan: study.PolicyPlan) -> dict:
        """What a training depends on: its plan, its datasets' inputs, and the inputs of the
        policy it starts from (``init_from``, recursively)."""
        inputs = {
            "plan": plan.training_dict(),
            "datasets": {d: _digest(dataset_inputs(self.study.dataset(d))) for d in plan.datasets},
            "train_version": TRAIN_VERSION,
            "checkpoint_every": CHECKPOINT_EVERY,
        }
        if plan.init_from is not None:
            inputs["init_from"] = _digest(self.policy_inputs(self.study.policy(plan.init_from)))
        return inputs

    def evaluation_inputs(self, plan: study.EvaluationPlan) -> dict:
        """The sweep's plan, its preset, and each policy's identity: the inputs hash of a policy
        the study trains, else the recipe's SHA-256 (file and checkpoint; the scripted expert)."""
        from evla_sim.policies import load_recipe

        policies = {
            name: self._policy_identity(self.study.policy(name)) if name in self._trained else load_recipe(name).sha256
            for name in plan.policies
        }
        return {
            "plan": plan.to_dict(),
            "preset": dataclasses.asdict(self.preset(plan)),
            "policies": policies,
            "eval_version": EVAL_VERSION,
            "code": code_settings(),
        }

    def _policy_identity(self, plan: study.PolicyPlan) -> str:
        """A trained policy's identity in an evaluation: its training inputs, and how its recipe
        executes it (``execution``; left out when empty, so older stamps still match)."""
        inputs = self.policy_inputs(plan)
        return _digest({**inputs, "execution": plan.execution} if plan.execution else inputs)

    def preset(self, plan: study.EvaluationPlan):
        """The evaluation's preset, cut to its ``variants`` and ``lux`` (ValueError naming a
        label or level the preset lacks)."""
        from evla_sim.bench.presets import get_preset

        preset = get_preset(plan.preset)
        if plan.lux:
            preset = preset.with_lux(plan.lux)
        if plan.variants:
            labels = {v.label: v for v in preset.variants}
            missing = [v for v in plan.variants if v not in labels]
            if missing:
                raise ValueError(f"preset {plan.preset!r} has no variant {missing}; its variants: {list(labels)}")
            preset = dataclasses.replace(preset, variants=tuple(labels[v] for v in plan.variants))
        return preset

    def dataset_status(self, plan: study.DatasetPlan) -> str:
        L = self.layout
        return status_of(read_stamp(L.dataset_stamp(plan.name)), dataset_inputs(plan), L.dataset(plan.name).exists())

    def policy_status(self, plan: study.PolicyPlan) -> str:
        """``done`` when the exported checkpoint's stamp matches; else the run folder's status
        (``stale`` when only an export from other inputs is there)."""
        L, inputs = self.layout, self.policy_inputs(plan)
        exported = read_stamp(L.checkpoint(plan.name) / STAMP)
        if status_of(exported, inputs, True) == "done" and L.recipe(plan.name).is_file():
            return "done"
        run = status_of(read_stamp(L.run(plan.name) / STAMP), inputs, L.run(plan.name).exists())
        if run == "todo" and L.checkpoint(plan.name).exists():
            return "stale"
        return run

    def _sync_recipe(self, plan: study.PolicyPlan) -> None:
        """Rewrite a trained policy's recipe when only its plan's ``execution`` changed (the
        checkpoint stands)."""
        recipe = self.layout.recipe(plan.name)
        if json.loads(recipe.read_text()).get("options") != plan.execution:
            write_recipe(self.layout, plan)

    def evaluation_status(self, plan: study.EvaluationPlan) -> str:
        folder = self.layout.results(plan.name)
        stamp = read_stamp(folder / STAMP)
        return status_of(stamp, self.evaluation_inputs(plan), (folder / "results.jsonl").exists())

    def status(self) -> list[dict]:
        """One row per stage: ``stage``, ``name``, ``status``, ``progress`` (episodes saved,
        steps trained or episodes scored, of the planned) and the seconds its stamp records."""
        L, rows = self.layout, []
        for plan in self.study.datasets:
            stamp = read_stamp(L.dataset_stamp(plan.name)) or {}
            saved = _count_lines(L.dataset(plan.name) / "meta" / "evla_sim" / "episodes.jsonl", '"status": "ok"')
            planned = plan.episodes_per_lux * len(plan.lux) + plan.recovery
            rows.append(self._row("record", plan.name, self.dataset_status(plan), f"{saved}/{planned} episodes", stamp))
        for plan in self.study.policies:
            stamp = read_stamp(L.checkpoint(plan.name) / STAMP) or read_stamp(L.run(plan.name) / STAMP) or {}
            status = self.policy_status(plan)
            step = plan.steps if status == "done" else _last_step(L.run(plan.name) / "loss.csv")
            rows.append(self._row("train", plan.name, status, f"{step}/{plan.steps} steps", stamp))
        for plan in self.study.evaluations:
            stamp = read_stamp(L.results(plan.name) / STAMP) or {}
            planned = len(self._jobs(plan))
            scored = _count_lines(L.results(plan.name) / "results.jsonl")
            rows.append(
                self._row("evaluate", plan.name, self.evaluation_status(plan), f"{scored}/{planned} episodes", stamp)
            )
        return rows

    @staticmethod
    def _row(stage: str, name: str, status: str, progress: str, stamp: dict) -> dict:
        return {"stage": stage, "name": name, "status": status, "progress": progress, "seconds": stamp.get("seconds")}

    # stages

    def record(self, names: list[str] | None = None, jobs: int = 2, needed_only: bool = False) -> list[str]:
        """Record the datasets ``names`` (default: all; with ``needed_only``, only those that a
        policy not yet done trains on) that are not done, ``jobs`` at a time; returns the
        children run."""
        children = self._record_children(names, jobs, needed_only)
        run_children(children, jobs, self.progress, self._keep_fds)
        return [c.name for c in children]

    def train(self, names: list[str] | None = None, jobs: int = 2) -> list[str]:
        """Train and export the policies ``names`` (default: all) that are not done, ``jobs``
        at a time (1 torch thread each when ``jobs`` > 1); their datasets must be done."""
        children = self._train_children(names, jobs, recording={})
        run_children(children, jobs, self.progress, self._keep_fds)
        return [c.name for c in children]

    def record_and_train(self, datasets: list[str] | None, policies: list[str] | None, jobs: int = 2) -> list[str]:
        """Both stages in one schedule: each training starts as soon as its datasets are
        recorded, beside the recordings still running."""
        recordings = self._record_children(datasets, jobs, needed_only=datasets is None)
        recording = {c.name.removeprefix("record "): c.name for c in recordings}
        children = recordings + self._train_children(policies, jobs, recording)
        run_children(children, jobs, self.progress, self._keep_fds)
        return [c.name for c in children]

    def _record_children(self, names: list[str] | None, jobs: int, needed_only: bool) -> list[Child]:
        plans = [self.study.dataset(n) for n in names] if names else list(self.study.datasets)
        if needed_only:
            need = {d for p in self.study.policies if self.policy_status(p) != "done" for d in p.datasets}
            plans = [p for p in plans if p.name in need]
        children = []
        for plan in plans:
            status = self.dataset_status(plan)
            if status == "done":
                continue
            if status == "stale":
                L = self.layout
                moved = move_stale(L, "data", plan.name, [L.dataset(plan.name), L.dataset_stamp(plan.name)])
                self.say(f"dataset {plan.name} was made from other inputs; moved it to {moved[0].parent}")
                status = "todo"
            children.append(self._record_child(plan, status, 1 if jobs > 1 else None))
        return children

    def _train_children(self, names: list[str] | None, jobs: int, recording: dict[str, str]) -> list[Child]:
        """The training children; ``recording`` maps the datasets recorded in the same schedule
        to their children's names (a training waits for those)."""
        plans = [self.study.policy(n) for n in names] if names else list(self.study.policies)
        children, training = [], {p.name for p in plans if self.policy_status(p) != "done"}
        for plan in plans:
            status = self.policy_status(plan)
            if status == "done":
                self._sync_recipe(plan)
                continue
            init = plan.init_from
            if init is not None and init not in training and self.policy_status(self.study.policy(init)) != "done":
                raise PipelineError(
                    f"policy {plan.name} starts from {init}, not trained yet: train it first (or name both in --only)"
                )
            missing = [
                d for d in plan.datasets if d not in recording and self.dataset_status(self.study.dataset(d)) != "done"
            ]
            if missing:
                raise PipelineError(
                    f"policy {plan.name} trains on {missing}, not recorded yet: run the record stage first"
                )
            if status == "stale":
                moved = move_stale(self.layout, "train", plan.name, [self.layout.run(plan.name)])
                if moved:
                    self.say(f"run {plan.name} was made from other inputs; moved it to {moved[0].parent}")
                status = "todo"
            child = self._train_child(plan, status, 1 if jobs > 1 else None)
            child.after = tuple(recording[d] for d in plan.datasets if d in recording)
            if init in training:
                child.after += (f"train {init}",)
            children.append(child)
        return children

    def evaluate(self, names: list[str] | None = None, workers: int | None = None) -> list[str]:
        """Run (or finish) the sweeps ``names`` (default: all) that are not done; every policy
        they score must be trained. Returns the names evaluated."""
        from evla_sim.bench.run_sweep import run_sweep

        plans = [self.study.evaluation(n) for n in names] if names else list(self.study.evaluations)
        ran = []
        for plan in plans:
            untrained = [
                p for p in plan.policies if p in self._trained and self.policy_status(self.study.policy(p)) != "done"
            ]
            if untrained:
                raise PipelineError(
                    f"evaluation {plan.name} scores {untrained}, not trained yet: run the train stage first"
                )
            for p in plan.policies:
                if p in self._trained:
                    self._sync_recipe(self.study.policy(p))
            status = self.evaluation_status(plan)
            if status == "done":
                continue
            folder = self.layout.results(plan.name)
            if status == "stale":
                moved = move_stale(self.layout, "results", plan.name, [folder])
                self.say(f"results {plan.name} were made from other inputs; moved them to {moved[0].parent}")
            inputs = self.evaluation_inputs(plan)
            previous = (read_stamp(folder / STAMP) or {}).get("seconds", 0.0) if status == "partial" else 0.0
            write_stamp(folder / STAMP, "evaluate", plan.name, inputs, False, previous)
            retried = ResultsFile(folder / "results.jsonl").drop_failed() if status == "partial" else 0
            self.say(
                f"evaluating {plan.name} ("
                + ("new" if status != "partial" else f"resumed, retrying {retried} failed episode(s)")
                + ")"
            )
            start = time.perf_counter()
            try:
                result = run_sweep(
                    self.preset(plan),
                    list(plan.policies),
                    folder,
                    **sweep_arguments(plan),
                    executor="pool",
                    workers=workers,
                    resume=status == "partial",
                    progress=self.progress,
                    label=plan.name,
                )
            except BaseException:  # Ctrl-C or an error: the stamp keeps the time this run spent
                write_stamp(
                    folder / STAMP, "evaluate", plan.name, inputs, False, previous + time.perf_counter() - start
                )
                raise
            seconds = previous + time.perf_counter() - start
            if result["failed"]:  # a failed episode would count as 0 in the tables: not done
                write_stamp(folder / STAMP, "evaluate", plan.name, inputs, False, seconds)
                raise PipelineError(
                    f"evaluation {plan.name}: {result['failed']} of {result['episodes']} episodes failed "
                    f"(their errors are in {folder / 'results.jsonl'}); it stays partial, and the next "
                    "evla-bench pipeline retries them"
                )
            write_stamp(folder / STAMP, "evaluate", plan.name, inputs, True, seconds)
            ran.append(plan.name)
        return ran

    def _jobs(self, plan: study.EvaluationPlan) -> list:
        """The sweep's episodes, as ``evla-bench run`` plans them."""
        from evla_sim.bench.sweep import plan_jobs

        return plan_jobs(self.preset(plan), list(plan.policies), **sweep_arguments(plan))

    def tables(self) -> list[Path]:
        """``benchmarks/results/paper_comparison.md`` and ``.json`` from the results there,
        after writing the report of each unfinished sweep's episodes so far (its results.json
        then says ``"partial": true``, and the comparison marks the table partial)."""
        from evla_sim.bench import paper_comparison
        from evla_sim.bench.run_sweep import report_so_far

        written = []
        for plan in self.study.evaluations:
            folder = self.layout.results(plan.name)
            if self.evaluation_status(plan) == "partial" and (folder / "results.jsonl").is_file():
                report_so_far(self.preset(plan), list(plan.policies), folder, **sweep_arguments(plan))
                written.append(folder / "results.json")
        return written + paper_comparison.write(self.layout.root / "benchmarks" / "results")

    def run(self, stages=STAGES, only: list[str] | None = None, jobs: int = 2, workers: int | None = None) -> None:
        """The ``stages`` in order; ``only`` restricts each stage to the named datasets,
        policies or evaluations (a stage with none of its kind named is skipped)."""
        unknown = sorted(set(only or ()) - self.study.names)
        if unknown:
            raise ValueError(f"unknown name(s) {unknown}; the study's: {', '.join(sorted(self.study.names))}")
        bad = [s for s in stages if s not in STAGES]
        if bad:
            raise ValueError(f"unknown stage(s) {bad}; stages: {', '.join(STAGES)}")
        self._use_recipes_here()

        def pick(items) -> list[str] | None:
            return None if not only else [i.name for i in items if i.name in only]

        with locked(self.layout) as lock_fd:
            self._keep_fds = (lock_fd,)
            datasets, policies = pick(self.study.datasets), pick(self.study.policies)
            record, train = "record" in stages and datasets != [], "train" in stages and policies != []
            if record and train:
                self.record_and_train(datasets, policies, jobs)
            elif record:
                self.record(datasets, jobs)
            elif train:
                self.train(policies, jobs)
            if "evaluate" in stages and pick(self.study.evaluations) != []:
                self.evaluate(pick(self.study.evaluations), workers)
            if "tables" in stages:
                for path in self.tables():
                    self.say(f"wrote {path}")

    # helpers

    def _use_recipes_here(self) -> None:
        """Put ``ROOT/policies`` first on the recipe search path (``EVLA_POLICY_PATH``), for this
        process and the sweep's workers, so the recipes this pipeline writes are the ones run."""
        from evla_sim.policies.recipes import POLICY_PATH_ENV

        here = str(self.layout.root / "policies")
        (self.layout.root / "policies").mkdir(parents=True, exist_ok=True)
        rest = [p for p in os.environ.get(POLICY_PATH_ENV, "").split(os.pathsep) if p and p != here]
        os.environ[POLICY_PATH_ENV] = os.pathsep.join([here, *rest])

    def _record_child(self, plan: study.DatasetPlan, status: str, threads: int | None) -> Child:
        L, inputs = self.layout, dataset_inputs(plan)
        stamp_path = L.dataset_stamp(plan.name)
        previous = (read_stamp(stamp_path) or {}).get("seconds", 0.0) if status == "partial" else 0.0
        out = L.dataset(plan.name)
        argv = [sys.executable, "-m", "evla_sim.data.cli", "--out", str(out), "--task", plan.task]
        argv += ["--lux", *(f"{lx:g}" for lx in plan.lux), "--episodes-per-lux", str(plan.episodes_per_lux)]
        argv += ["--recovery", str(plan.recovery), "--recovery-lux", f"{plan.recovery_lux:g}"]
        argv += ["--seed", str(plan.seed), "--no-progress", "--json", str(L.root / "data" / f"{plan.name}.record.json")]
        if status == "partial" and (out / "meta").exists():
            argv.append("--resume")
        write_stamp(stamp_path, "record", plan.name, inputs, False, previous)
        return Child(
            f"record {plan.name}",
            argv,
            L.logs / f"record-{plan.name}.log",
            child_env(threads),
            lambda s: write_stamp(stamp_path, "record", plan.name, inputs, True, previous + s),
        )

    def _train_child(self, plan: study.PolicyPlan, status: str, threads: int | None) -> Child:
        L, inputs = self.layout, self.policy_inputs(plan)
        run = L.run(plan.name)
        stamp_path = run / STAMP
        previous = (read_stamp(stamp_path) or {}).get("seconds", 0.0) if status == "partial" else 0.0
        run.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "evla_sim.train.cli", "--dataset", *(str(L.dataset(d)) for d in plan.datasets)]
        argv += ["--out", str(run), "--steps", str(plan.steps), "--batch-size", str(plan.batch_size)]
        argv += ["--checkpoint-every", str(CHECKPOINT_EVERY), "--cache-dir", str(L.cache), "--no-progress"]
        argv += ["--export", str(L.checkpoint(plan.name))]
        if threads:
            argv += ["--threads", str(threads)]
        if status == "partial" and any(run.glob("checkpoints/[0-9]*/training_state.pt")):
            argv.append("--resume")
        else:
            config = run / "config.json"
            write_atomic(config, json.dumps(plan.config).encode())
            argv += ["--fusion", plan.fusion, "--seed", str(plan.seed), "--config-json", str(config)]
            if plan.init_from is not None:
                argv += ["--init-from", str(L.checkpoint(plan.init_from))]
        write_stamp(stamp_path, "train", plan.name, inputs, False, previous)

        def finish(seconds: float) -> None:
            write_recipe(L, plan)
            stamp = write_stamp(stamp_path, "train", plan.name, inputs, True, previous + seconds)
            write_atomic(L.checkpoint(plan.name) / STAMP, (json.dumps(stamp, indent=1, sort_keys=True) + "\n").encode())

        return Child(f"train {plan.name}", argv, L.logs / f"train-{plan.name}.log", child_env(threads), finish)


def sweep_arguments(plan: study.EvaluationPlan) -> dict:
    """The evaluation's configurations, seeds and episode cut, as keyword arguments of
    :func:`~evla_sim.bench.run_sweep.run_sweep` and :func:`~evla_sim.bench.run_sweep.report_so_far`."""
    return {
        "configs": None if plan.configs is None else list(plan.configs),
        "seeds": plan.seeds,
        "env_kwargs": {"max_episode_steps": plan.max_episode_steps},
    }


def write_recipe(layout: Layout, plan: study.PolicyPlan) -> Path:
    """``policies/<name>.json``: the recipe of an exported policy, reading the event frame the
    checkpoint was trained on, with the plan's ``execution`` as its options."""
    training = json.loads((layout.checkpoint(plan.name) / "training.json").read_text())
    config = training["config"]
    recipe = {
        "name": plan.name,
        "kind": "entry_point",
        "description": (
            f"{plan.summary}; {plan.steps} steps at batch {plan.batch_size} by `evla-bench pipeline` "
            f"({config['image_width']}x{config['image_height']} input, "
            f"{training.get('parameters', 0) / 1e6:.2f} M parameters). The checkpoint's training.json holds "
            "its config, datasets, training time and final loss."
        ),
        "event_frame": config.get("event_frame") if config["fusion"] != "image" else None,
        "checkpoint": f"checkpoints/{plan.name}",
        "entry_point": "evla_sim.policies.evla.rollout_policy:make_evla_policy",
        "options": dict(plan.execution),
    }
    path = layout.recipe(plan.name)
    write_atomic(path, (json.dumps(recipe, indent=2) + "\n").encode())
    return path


@contextmanager
def locked(layout: Layout):
    """Hold ``runs/pipeline.lock`` for the block; yields its file descriptor, which the
    children inherit so that the lock outlives a killed pipeline while its children run.
    PipelineError when another pipeline (or a child of one) holds it."""
    path = layout.root / "runs" / "pipeline.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise PipelineError(
                f"another evla-bench pipeline, or a recording or training it started, runs in {layout.root} "
                f"(it holds {path})"
            ) from None
        handle.write(str(os.getpid()))
        handle.flush()
        yield handle.fileno()
