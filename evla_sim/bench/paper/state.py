"""What the paper study's stages depend on and where each stands: the inputs hashed into every
stamp (a training's plan, datasets and warm start; an evaluation's plan, preset and policies)
and the status of each dataset, policy and evaluation (done, partial, stale, todo), read from
the stamps under the checkout (:mod:`evla_sim.bench.paper.stamps`). Nothing here writes."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from evla_sim.bench.paper import study
from evla_sim.bench.paper.stamps import (
    CHECKPOINT_EVERY,
    EVAL_VERSION,
    STAMP,
    TRAIN_VERSION,
    Layout,
    code_settings,
    count_lines,
    dataset_inputs,
    digest,
    last_step,
    read_stamp,
    status_of,
)
from evla_sim.data.metadata import format_problem, metadata_path


class StudyState:
    """The inputs and statuses of ``plan``'s stages in the checkout ``root``."""

    def __init__(self, root: str | Path, plan: study.Study = study.PAPER_STUDY):
        self.layout = Layout(Path(root).resolve())
        self.study = plan
        self._trained = {p.name for p in plan.policies}

    def dataset_inputs(self, plan: study.DatasetPlan) -> dict:
        """What a recording depends on: its plan and the code settings
        (:func:`~evla_sim.bench.paper.stamps.dataset_inputs`), and for a DAgger dataset the
        inputs of the policy that drives it (``dagger_policy``, recursively)."""
        inputs = dataset_inputs(plan)
        if plan.dagger_policy is not None:
            inputs["dagger_policy"] = digest(self.policy_inputs(self.study.policy(plan.dagger_policy)))
        return inputs

    def policy_inputs(self, plan: study.PolicyPlan) -> dict:
        """What a training depends on: its plan, its datasets' inputs, and the inputs of the
        policy it starts from (``init_from``, recursively)."""
        inputs = {
            "plan": plan.training_dict(),
            "datasets": {d: digest(self.dataset_inputs(self.study.dataset(d))) for d in plan.datasets},
            "train_version": TRAIN_VERSION,
            "checkpoint_every": CHECKPOINT_EVERY,
        }
        if plan.init_from is not None:
            inputs["init_from"] = digest(self.policy_inputs(self.study.policy(plan.init_from)))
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
            "preset": self.preset(plan).to_dict(),
            "policies": policies,
            "eval_version": EVAL_VERSION,
            "code": code_settings(),
        }

    def _policy_identity(self, plan: study.PolicyPlan) -> str:
        """A trained policy's identity in an evaluation: its training inputs, and how its recipe
        executes it (``execution``; left out when empty, so older stamps still match)."""
        inputs = self.policy_inputs(plan)
        return digest({**inputs, "execution": plan.execution} if plan.execution else inputs)

    def preset(self, plan: study.EvaluationPlan):
        """The evaluation's preset, cut to its ``variants``, ``lux`` and ``tasks`` (ValueError
        naming a label, level or task the preset lacks)."""
        preset = plan.preset
        if plan.lux:
            preset = preset.with_lux(plan.lux)
        if plan.tasks:
            missing = [t for t in plan.tasks if t not in preset.tasks]
            if missing:
                raise ValueError(f"preset {plan.preset.name!r} has no task {missing}; its tasks: {list(preset.tasks)}")
            preset = dataclasses.replace(preset, tasks=tuple(t for t in preset.tasks if t in plan.tasks))
        if plan.variants:
            labels = {v.label: v for v in preset.variants}
            missing = [v for v in plan.variants if v not in labels]
            if missing:
                raise ValueError(f"preset {plan.preset.name!r} has no variant {missing}; its variants: {list(labels)}")
            preset = dataclasses.replace(preset, variants=tuple(labels[v] for v in plan.variants))
        return preset

    def dataset_status(self, plan: study.DatasetPlan) -> str:
        """The stamp's status; ``stale`` also for a dataset of an older evla-sim format (it is
        recorded again, while the policies trained on its frames stay done)."""
        L = self.layout
        stamp = read_stamp(L.dataset_stamp(plan.name))
        status = status_of(stamp, self.dataset_inputs(plan), L.dataset(plan.name).exists())
        meta = metadata_path(L.dataset(plan.name))
        if status != "todo" and meta.is_file() and format_problem(L.dataset(plan.name), json.loads(meta.read_text())):
            return "stale"
        return status

    def kept(self, name: str) -> bool:
        """Whether the policy ``name`` is exported to ``policies/`` (committed), not to
        ``runs/stages/``: every policy but a stage that only warm-starts others."""
        return not self.study.intermediate(name)

    def checkpoint(self, name: str) -> Path:
        return self.layout.checkpoint(name, self.kept(name))

    def recipe(self, name: str) -> Path:
        return self.layout.recipe(name, self.kept(name))

    def policy_status(self, plan: study.PolicyPlan) -> str:
        """``done`` when the exported checkpoint's stamp matches; else the run folder's status
        (``stale`` when only an export from other inputs is there), with a finished run whose
        export or recipe is missing counted ``partial``: resuming it exports its last checkpoint
        without training a step (a follower's ``--init-from`` needs the export)."""
        L, inputs = self.layout, self.policy_inputs(plan)
        exported = read_stamp(self.checkpoint(plan.name) / STAMP)
        if status_of(exported, inputs, True) == "done" and self.recipe(plan.name).is_file():
            return "done"
        run = status_of(read_stamp(L.run(plan.name) / STAMP), inputs, L.run(plan.name).exists())
        if run == "done":
            return "partial"
        if run == "todo" and self.checkpoint(plan.name).exists():
            return "stale"
        return run

    def to_train(self, statuses: dict[str, str] | None = None) -> list[study.PolicyPlan]:
        """The policies a full train stage trains: each not done, less the intermediate stages
        (:meth:`~evla_sim.bench.paper.study.Study.intermediate`) whose followers are all done or
        need them no more; ``statuses`` (name to :meth:`policy_status`) saves reading stamps."""
        statuses = statuses if statuses is not None else {p.name: self.policy_status(p) for p in self.study.policies}
        needed: set[str] = set()
        for plan in reversed(self.study.policies):  # a follower is listed after the policy it starts from
            if statuses[plan.name] == "done":
                continue
            followers = [p.name for p in self.study.policies if p.init_from == plan.name]
            if not self.study.intermediate(plan.name) or any(f in needed for f in followers):
                needed.add(plan.name)
        return [p for p in self.study.policies if p.name in needed]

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
            saved = count_lines(L.dataset(plan.name) / "meta" / "evla_sim" / "episodes.jsonl", '"status": "ok"')
            planned = plan.episodes_per_lux * len(plan.lux) + plan.recovery
            rows.append(self._row("record", plan.name, self.dataset_status(plan), f"{saved}/{planned} episodes", stamp))
        statuses = {p.name: self.policy_status(p) for p in self.study.policies}
        needed = {p.name for p in self.to_train(statuses)}
        for plan in self.study.policies:
            stamp = read_stamp(self.checkpoint(plan.name) / STAMP) or read_stamp(L.run(plan.name) / STAMP) or {}
            status = statuses[plan.name]
            step = plan.steps if status == "done" else last_step(L.run(plan.name) / "loss.csv")
            if status != "done" and plan.name not in needed:
                status = "not needed"  # an intermediate stage whose followers are done
            rows.append(self._row("train", plan.name, status, f"{step}/{plan.steps} steps", stamp))
        for plan in self.study.evaluations:
            stamp = read_stamp(L.results(plan.name) / STAMP) or {}
            planned = len(self._jobs(plan))
            scored = count_lines(L.results(plan.name) / "results.jsonl")
            rows.append(
                self._row("evaluate", plan.name, self.evaluation_status(plan), f"{scored}/{planned} episodes", stamp)
            )
        return rows

    @staticmethod
    def _row(stage: str, name: str, status: str, progress: str, stamp: dict) -> dict:
        return {"stage": stage, "name": name, "status": status, "progress": progress, "seconds": stamp.get("seconds")}

    def sweep(self, plan: study.EvaluationPlan):
        """The evaluation's :class:`~evla_sim.bench.sweeps.run_sweep.Sweep`: its preset (cut as
        :meth:`preset` says) and policies at its configurations and seeds, each episode cut at
        its ``max_episode_steps``."""
        from evla_sim.bench.sweeps.run_sweep import Sweep

        return Sweep(
            self.preset(plan),
            plan.policies,
            configs=plan.configs,
            seeds=plan.seeds,
            env_kwargs={"max_episode_steps": plan.max_episode_steps},
        )

    def _jobs(self, plan: study.EvaluationPlan) -> list:
        """The sweep's episodes, as ``evla-bench run`` plans them."""
        return self.sweep(plan).jobs()
