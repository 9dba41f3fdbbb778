"""``evla-bench pipeline``: the paper study (:mod:`evla_sim.bench.paper.study`) as one resumable
pipeline, record -> train -> evaluate -> tables.

Outputs, under a root folder (run it in the source checkout to reuse the committed policies and
results; its ``policies/`` is put first on the recipe search path, ``EVLA_POLICY_PATH``):

* ``data/<dataset>/``: the recorded demonstrations (regenerated, never committed);
* ``runs/<policy>/``: a training run (checkpoints every 250 steps, loss.csv); the policy is
  exported to ``policies/checkpoints/<policy>/`` with its recipe ``policies/<policy>.json``
  (both committed); a stage that only warm-starts another policy (an adapter's Event stage)
  goes to ``runs/stages/`` the same way and is not committed;
* ``benchmarks/results/<evaluation>/``: a sweep's table, heatmap, CSV and JSON (committed);
* ``benchmarks/results/paper_comparison.md`` / ``.json``: the sim's tables beside the paper's.

Every output holds a stamp, ``pipeline.json`` (``data/<dataset>.pipeline.json`` for a dataset),
naming the hash of its inputs: the stage's plan fields, the hashes of the stages it reads, and
the code settings that change what it makes (:mod:`evla_sim.bench.paper.stamps`: ``DATA_VERSION``,
the sensor's and the expert's default settings, ``TRAIN_VERSION``, ``EVAL_VERSION``). A stage is

* ``done`` when its stamp is complete and the hash matches: it is skipped;
* ``partial`` when the stamp matches but is not complete: it resumes (``evla-record --resume``
  skips saved episodes, ``evla-train --resume`` continues from its newest checkpoint, a sweep
  skips finished episodes), so a kill loses at most one episode or one checkpoint interval;
* ``stale`` when the hash differs: the old output is moved to ``runs/stale/`` (nothing is
  deleted) and the stage runs again;
* ``todo`` otherwise.

Datasets are recorded, and such a stage trained, only when a policy that is not done needs
them, so a fresh clone with the committed checkpoints goes straight to evaluation. Recording
and training run as child processes, ``jobs`` at a time (each with 1 torch thread when ``jobs``
> 1; a training starts as soon as its datasets are recorded, beside the recordings still
running), logging to ``runs/logs/``; children die with the pipeline (Linux
``PR_SET_PDEATHSIG``), and a lock file (``runs/pipeline.lock``) refuses a second pipeline in the
same checkout.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from evla_sim.bench.paper import study
from evla_sim.bench.paper.carry_over import carry_over, reusable_policies
from evla_sim.bench.paper.pipeline_processes import Child, PipelineError, child_env, run_children
from evla_sim.bench.paper.stamps import (
    CHECKPOINT_EVERY,
    STAGES,
    STAMP,
    locked,
    move_stale,
    read_stamp,
    write_recipe,
    write_stamp,
)
from evla_sim.bench.paper.state import StudyState
from evla_sim.records import ResultsFile, write_atomic

# -- the pipeline -----------------------------------------------------------------------------


class Pipeline(StudyState):
    """The stages of ``study`` (default: the paper study) in the source checkout ``root``; what
    each stage's inputs and status are is :class:`~evla_sim.bench.paper.state.StudyState`'s."""

    def __init__(self, root: str | Path, plan: study.Study = study.PAPER_STUDY, progress: bool = True):
        super().__init__(root, plan)
        self.progress = progress
        self._keep_fds: tuple[int, ...] = ()

    def say(self, text: str) -> None:
        if self.progress:
            print(f"evla-bench pipeline: {text}", flush=True)

    def _sync_recipe(self, plan: study.PolicyPlan) -> None:
        """Rewrite a trained policy's recipe when only its plan's ``execution`` changed (the
        checkpoint stands)."""
        recipe = self.recipe(plan.name)
        if json.loads(recipe.read_text()).get("options") != plan.execution:
            write_recipe(self.layout, plan, self.kept(plan.name))

    # stages

    def record(self, names: list[str] | None = None, jobs: int = 2, needed_only: bool = False) -> list[str]:
        """Record the datasets ``names`` (default: all; with ``needed_only``, only those that a
        policy not yet done trains on) that are not done, ``jobs`` at a time; returns the
        children run. A DAgger dataset's policy must be trained (else :meth:`record_and_train`)."""
        children = self._record_children(names, jobs, needed_only)
        self._after_dagger_policies(children, training=set())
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
        children = self._record_and_train_children(datasets, policies, jobs)
        run_children(children, jobs, self.progress, self._keep_fds)
        return [c.name for c in children]

    def _record_and_train_children(self, datasets: list[str] | None, policies: list[str] | None, jobs: int):
        recordings = self._record_children(datasets, jobs, needed_only=datasets is None)
        recording = {c.name.removeprefix("record "): c.name for c in recordings}
        trainings = self._train_children(policies, jobs, recording)
        self._after_dagger_policies(recordings, {c.name.removeprefix("train ") for c in trainings})
        return recordings + trainings

    def _after_dagger_policies(self, recordings: list[Child], training: set[str]) -> None:
        """Make each DAgger recording wait for the training of the policy that drives it
        (``training``: the policies trained in the same schedule); PipelineError when that
        policy is neither trained nor in the schedule."""
        for child in recordings:
            driver = self.study.dataset(child.name.removeprefix("record ")).dagger_policy
            if driver is None:
                continue
            if driver in training:
                child.after += (f"train {driver}",)
            elif self.policy_status(self.study.policy(driver)) != "done":
                raise PipelineError(
                    f"dataset {child.name.removeprefix('record ')} is DAgger episodes driven by policy {driver}, "
                    "not trained yet: run the record and train stages together (or train it first)"
                )

    def _record_children(self, names: list[str] | None, jobs: int, needed_only: bool) -> list[Child]:
        plans = [self.study.dataset(n) for n in names] if names else list(self.study.datasets)
        if needed_only:
            need = {d for p in self.to_train() for d in p.datasets}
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
        statuses = {p.name: self.policy_status(p) for p in self.study.policies}  # each reads its stamps once
        if names:
            plans = [self.study.policy(n) for n in names]
            due = {p.name for p in plans if statuses[p.name] != "done"}
        else:  # every policy not done, less the intermediate stages no policy to train starts from
            plans = list(self.study.policies)
            due = {p.name for p in self.to_train(statuses)}
        children = []
        for plan in plans:
            status = statuses[plan.name]
            if status == "done":
                self._sync_recipe(plan)
                continue
            if plan.name not in due:
                continue
            init = plan.init_from
            if init is not None and init not in due and statuses[init] != "done":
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
            if init in due:
                child.after += (f"train {init}",)
            children.append(child)
        return children

    def evaluate(self, names: list[str] | None = None, workers: int | None = None) -> list[str]:
        """Run (or finish) the sweeps ``names`` (default: all) that are not done; every policy
        they score must be trained. Returns the names evaluated."""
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
            inputs = self.evaluation_inputs(plan)
            kept = 0
            if status == "stale":
                old_inputs = (read_stamp(folder / STAMP) or {}).get("inputs")
                moved = move_stale(self.layout, "results", plan.name, [folder])
                self.say(f"results {plan.name} were made from other inputs; moved them to {moved[0].parent}")
                reusable = reusable_policies(old_inputs, inputs)
            previous = (read_stamp(folder / STAMP) or {}).get("seconds", 0.0) if status == "partial" else 0.0
            write_stamp(folder / STAMP, "evaluate", plan.name, inputs, False, previous)
            if status == "stale" and reusable:
                kept = carry_over(moved[0] / "results.jsonl", folder / "results.jsonl", reusable)
                self.say(f"kept {kept} episodes of the unchanged {', '.join(reusable)} (carry_over)")
            retried = ResultsFile(folder / "results.jsonl").drop_failed() if status == "partial" else 0
            self.say(
                f"evaluating {plan.name} ("
                + ("new" if status != "partial" else f"resumed, retrying {retried} failed episode(s)")
                + ")"
            )
            start = time.perf_counter()
            try:
                result = self.sweep(plan).run(
                    folder,
                    executor="pool",
                    workers=workers,
                    resume=status == "partial" or kept > 0,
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

    def tables(self) -> list[Path]:
        """``benchmarks/results/paper_comparison.md`` and ``.json`` and the significance tests
        from the results there, after writing the report of each unfinished sweep's episodes so
        far (its results.json then says ``"partial": true``, and the comparison marks the table
        partial); a stale sweep's table is marked stale and its tests left out."""
        from evla_sim.bench.paper import paper_comparison, significance

        written = []
        statuses = {plan.name: self.evaluation_status(plan) for plan in self.study.evaluations}  # stamps read once
        for plan in self.study.evaluations:
            folder = self.layout.results(plan.name)
            if statuses[plan.name] == "partial" and (folder / "results.jsonl").is_file():
                self.sweep(plan).report(folder)
                written.append(folder / "results.json")
        results = self.layout.root / "benchmarks" / "results"
        stale = frozenset(name for name, status in statuses.items() if status == "stale")
        return written + paper_comparison.write(results, stale) + significance.write(results, stale)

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
        L, inputs = self.layout, self.dataset_inputs(plan)
        stamp_path = L.dataset_stamp(plan.name)
        previous = (read_stamp(stamp_path) or {}).get("seconds", 0.0) if status == "partial" else 0.0
        out = L.dataset(plan.name)
        argv = [sys.executable, "-m", "evla_sim.data.cli", "--out", str(out), "--task", plan.task]
        argv += ["--lux", *(f"{lx:g}" for lx in plan.lux), "--episodes-per-lux", str(plan.episodes_per_lux)]
        argv += ["--recovery", str(plan.recovery), "--recovery-lux", f"{plan.recovery_lux:g}"]
        argv += ["--seed", str(plan.seed), "--no-progress", "--json", str(L.root / "data" / f"{plan.name}.record.json")]
        if plan.action_noise_deg:
            argv += ["--action-noise-deg", f"{plan.action_noise_deg:g}"]
        if plan.action_noise_correlation_s:
            argv += ["--action-noise-correlation-s", f"{plan.action_noise_correlation_s:g}"]
        if plan.expert != "timed":
            argv += ["--expert", plan.expert]
        if plan.dagger_policy is not None:  # its recipe is policies/<name>.json, first on EVLA_POLICY_PATH
            argv += ["--dagger-policy", plan.dagger_policy]
        if plan.max_episode_steps is not None:
            argv += ["--max-episode-steps", str(plan.max_episode_steps)]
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
        argv += ["--export", str(self.checkpoint(plan.name))]
        if threads:
            argv += ["--threads", str(threads)]
        if status == "partial" and any(run.glob("checkpoints/[0-9]*/training_state.pt")):
            argv.append("--resume")
        else:
            config = run / "config.json"
            write_atomic(config, json.dumps(plan.config).encode())
            argv += ["--fusion", plan.fusion, "--seed", str(plan.seed), "--config-json", str(config)]
            if plan.init_from is not None:
                argv += ["--init-from", str(self.checkpoint(plan.init_from))]
        write_stamp(stamp_path, "train", plan.name, inputs, False, previous)

        def finish(seconds: float) -> None:
            write_recipe(L, plan, self.kept(plan.name))
            stamp = write_stamp(stamp_path, "train", plan.name, inputs, True, previous + seconds)
            write_atomic(
                self.checkpoint(plan.name) / STAMP, (json.dumps(stamp, indent=1, sort_keys=True) + "\n").encode()
            )

        return Child(f"train {plan.name}", argv, L.logs / f"train-{plan.name}.log", child_env(threads), finish)
