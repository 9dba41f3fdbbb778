"""The bookkeeping of ``evla-bench pipeline`` (:mod:`evla_sim.bench.paper.pipeline`): where each
stage's output lives (:class:`Layout`), the stamps that name the hash of its inputs and say
whether it is done, partial, stale or to do, the code settings in those hashes, the recipe a
trained policy gets, and the lock that keeps a second pipeline out of the checkout."""

from __future__ import annotations

import dataclasses
import fcntl
import hashlib
import json
import os
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from evla_sim.bench.paper import study
from evla_sim.bench.paper.pipeline_processes import PipelineError
from evla_sim.records import write_atomic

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

    def policies(self, kept: bool = True) -> Path:
        """Where exported policies live: ``policies/`` for the study's products, committed
        beside the code; ``runs/stages/`` (not committed) for a stage that only warm-starts
        another policy (:meth:`~evla_sim.bench.paper.study.Study.intermediate`)."""
        return self.root / "policies" if kept else self.root / "runs" / "stages"

    def checkpoint(self, name: str, kept: bool = True) -> Path:
        return self.policies(kept) / "checkpoints" / name

    def recipe(self, name: str, kept: bool = True) -> Path:
        return self.policies(kept) / f"{name}.json"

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


def digest(payload: dict) -> str:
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
        "hash": digest(inputs),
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
    if stamp.get("hash") != digest(inputs):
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


def count_lines(path: Path, containing: str = "") -> int:
    """Lines of a text file that contain ``containing`` (0 when the file is missing)."""
    try:
        return sum(containing in line for line in path.read_text().splitlines() if line.strip())
    except FileNotFoundError:
        return 0


def last_step(loss_csv: Path) -> int:
    """The last step logged in a run's loss.csv (0 when there is none)."""
    try:
        last = loss_csv.read_text().strip().splitlines()[-1]
        return int(last.split(",")[0])
    except (FileNotFoundError, IndexError, ValueError):
        return 0


def write_recipe(layout: Layout, plan: study.PolicyPlan, kept: bool = True) -> Path:
    """``<name>.json`` beside its checkpoint's folder (:meth:`Layout.policies`): the recipe of an
    exported policy, reading the event frame the checkpoint was trained on, with the plan's
    ``execution`` as its options."""
    training = json.loads((layout.checkpoint(plan.name, kept) / "training.json").read_text())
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
    path = layout.recipe(plan.name, kept)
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
