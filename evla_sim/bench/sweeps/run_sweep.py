"""``evla-bench run``: a :class:`Sweep` (what runs), executed resumably into a folder, with its
tables and results written there."""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from pathlib import Path

from tqdm.auto import tqdm

from evla_sim.bench.sweeps import report
from evla_sim.bench.sweeps.presets import Preset
from evla_sim.bench.sweeps.sweep import Job, execute, execution_order, plan_jobs, run_job
from evla_sim.provenance import run_context
from evla_sim.records import ResultsFile, write_atomic


@dataclasses.dataclass(frozen=True)
class Sweep:
    """What a sweep runs: every policy (recipe names) under every task, variant and condition of
    ``preset`` (``tasks=None``: the preset's), at the fixed configurations ``configs`` (None: all
    10) x ``seeds``, or ``random_spawns`` random spawns per cell instead, each env made with
    ``env_kwargs`` (e.g. ``max_episode_steps``). The one description that running
    (:meth:`run`), resuming (``run(resume=True)``, which checks the folder holds this sweep) and
    reporting an unfinished run (:meth:`report`) share."""

    preset: Preset
    policies: tuple[str, ...]
    tasks: tuple[str, ...] | None = None
    configs: tuple[int, ...] | None = None
    seeds: tuple[int, ...] = (0,)
    random_spawns: int = 0
    env_kwargs: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):  # lists from a CLI or a caller become tuples: the sweep is a value
        for name in ("policies", "tasks", "configs", "seeds"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, tuple):
                object.__setattr__(self, name, tuple(value))
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs or {}))

    def jobs(self) -> list[Job]:
        """Every episode, in table order (:func:`~evla_sim.bench.sweeps.sweep.plan_jobs`)."""
        return plan_jobs(
            self.preset, self.policies, self.tasks, self.configs, self.seeds, self.random_spawns, self.env_kwargs
        )

    def recipes(self) -> dict:
        """{name: :class:`~evla_sim.policies.recipes.Recipe`} of the policies (an unknown name
        raises before any work)."""
        from evla_sim.policies import load_recipe

        return {name: load_recipe(name) for name in self.policies}

    def run(
        self,
        out_dir: Path,
        *,
        executor: str = "pool",
        workers: int | None = None,
        address: str | None = None,
        retries: int = 1,
        resume: bool = False,
        progress: bool = True,
        rerun_dir: str | None = None,
        rerun_failed_only: bool = False,
        label: str | None = None,
    ) -> dict:
        """Run (or, with ``resume``, finish) the sweep into ``out_dir``; returns the summary
        written to results.json. ``label`` names the progress bar (default: the preset's name);
        the pipeline passes its evaluation's name, since two of its evaluations can share one
        preset."""
        from evla_sim.policies.recipes import check_recipe

        recipes = self.recipes()
        for recipe in recipes.values():  # its entry point, checkpoint config and variants' event frames
            check_recipe(recipe, None, [v.event_frame for v in self.preset.variants])
        if rerun_dir is not None:
            from evla_sim.viz.rerun_io import import_rerun

            import_rerun()  # a missing viz extra is one clear error here, not a failure per episode
        jobs = self.jobs()
        out_dir = Path(out_dir)
        results = ResultsFile(out_dir / "results.jsonl")
        if out_dir.exists() and not out_dir.is_dir():
            raise ValueError(f"--out {str(out_dir)!r} exists and is not a directory")
        if results.path.exists() and not resume:
            raise ValueError(
                f"{results.path} already exists: pass --resume to finish that run, or choose another --out"
            )
        out_dir.mkdir(parents=True, exist_ok=True)
        self._check_and_write_plan(out_dir / "plan.json", jobs, resume)

        done = saved_records(results, jobs, repair=True)
        todo = execution_order([j for j in jobs if j.key not in done])
        bar = tqdm(
            total=len(jobs),
            initial=len(done),
            desc=f"{label or self.preset.name} episodes",
            unit="ep",
            disable=not progress,
        )
        start = time.perf_counter()

        def on_result(record: dict) -> None:
            results.append(record)
            done[record["key"]] = record
            bar.update()

        runner = run_job
        if rerun_dir is not None:
            runner = functools.partial(
                run_job, rerun_dir=str(Path(rerun_dir).resolve()), rerun_failed_only=rerun_failed_only
            )
        execute(todo, executor, on_result, workers=workers, address=address, retries=retries, runner=runner)
        bar.close()
        wall = time.perf_counter() - start
        run = {
            "executor": executor,
            "workers": workers,
            "episodes_this_invocation": len(todo),
            "wall_s_this_invocation": wall,
            "episodes_per_hour": 3600 * len(todo) / wall if todo and wall > 0 else None,
        }
        return write_report(out_dir, self.preset, recipes, variant_notes(self.preset, recipes), jobs, done, run)

    def _check_and_write_plan(self, plan_path: Path, jobs: list[Job], resume: bool) -> None:
        """``plan.json``: the sweep's job keys and env arguments; on a resume, ValueError when
        the folder's plan is another sweep's."""
        plan = {
            "preset": self.preset.name,
            "policies": list(self.policies),
            "jobs": [j.key for j in jobs],
            "env_kwargs": self.env_kwargs,
        }
        if resume and plan_path.exists():
            previous = json.loads(plan_path.read_text())
            if previous.get("jobs") != plan["jobs"]:
                raise ValueError(f"{plan_path} describes a different sweep than this command; use another --out")
            if previous.get("env_kwargs", plan["env_kwargs"]) != plan["env_kwargs"]:  # older plans lack them
                raise ValueError(
                    f"{plan_path}: the sweep ran with the env arguments {previous['env_kwargs']}, this command "
                    f"gives {plan['env_kwargs']} (--width, --height, --max-episode-steps): a resume must keep "
                    "them; use another --out"
                )
        write_atomic(plan_path, json.dumps(plan, indent=1).encode())

    def report(self, out_dir: Path) -> dict:
        """Write the report (:func:`write_report`) of the episodes an unfinished run of this
        sweep in ``out_dir`` has saved, running none.

        Raises:
            ValueError: ``out_dir`` holds no results.jsonl, or results of another sweep.
        """
        recipes = self.recipes()
        jobs = self.jobs()
        results = ResultsFile(Path(out_dir) / "results.jsonl")
        if not results.path.is_file():
            raise ValueError(f"{results.path} does not exist: no episode of this sweep has run")
        done = saved_records(results, jobs, repair=False)
        notes = variant_notes(self.preset, recipes)
        return write_report(Path(out_dir), self.preset, recipes, notes, jobs, done, {"episodes_this_invocation": 0})


def run_sweep(
    preset: Preset,
    policies: list[str],
    out_dir: Path,
    *,
    tasks=None,
    configs=None,
    seeds=(0,),
    random_spawns: int = 0,
    env_kwargs: dict | None = None,
    **run_options,
) -> dict:
    """``Sweep(preset, policies, tasks, configs, seeds, random_spawns, env_kwargs).run(out_dir,
    **run_options)``: a sweep described and run in one call (:class:`Sweep`, :meth:`Sweep.run`)."""
    return Sweep(preset, policies, tasks, configs, seeds, random_spawns, env_kwargs).run(out_dir, **run_options)


def saved_records(results: ResultsFile, jobs: list, repair: bool) -> dict[str, dict]:
    """The records ``results`` holds, by job key (``repair``: as :meth:`ResultsFile.load`).

    Raises:
        ValueError: it holds a job that is not one of ``jobs`` (another sweep's results).
    """
    done = results.load(repair=repair)
    unknown = set(done) - {j.key for j in jobs}
    if unknown:
        raise ValueError(f"{results.path} holds {len(unknown)} job(s) not in this sweep, e.g. {min(unknown)!r}")
    return done


def variant_notes(preset: Preset, recipes: dict) -> list[str]:
    """A note per policy whose rows under every variant of ``preset`` are the same input: one
    that reads no event frame where the variants change only the event frame, and the scripted
    expert (it reads no camera) where they change the sensor."""
    if len(preset.variants) < 2:
        return []
    sensor = any(v.sensor for v in preset.variants)
    what = "reads no camera" if sensor else "reads no event frame"
    return [
        f"{name} {what}: the {len(preset.variants)} variants of preset {preset.name!r} "
        f"({', '.join(v.label for v in preset.variants)}) give it the same input"
        for name, r in recipes.items()
        if (r.kind == "scripted" if sensor else r.event_frame is None)
    ]


def write_report(
    out_dir: Path, preset: Preset, recipes: dict, notes: list[str], jobs: list, done: dict, run: dict
) -> dict:
    """Write results.json, results.csv, table.txt and heatmap.png of the ``done`` records
    (by job key) of the sweep ``jobs`` into ``out_dir``; returns the results.json summary.
    When some jobs have no record yet, ``partial`` says how many ran, and the tables hold
    only the episodes that did."""
    records = [done[j.key] for j in jobs if j.key in done]
    summary = report.cells(records, [j.to_dict() for j in jobs])
    partial = len(records) < len(jobs)
    title = f"evla-sim {preset.name}: {preset.description}"
    if partial:
        title += f" (partial: {len(records)} of {len(jobs)} episodes)"
    result = {
        "benchmark": "run",
        "preset": preset.name,
        "description": preset.description,
        "policies": {
            name: {
                "path": r.path,
                "sha256": r.sha256,
                "kind": r.kind,
                "event_frame": None if r.event_frame is None else r.event_frame.to_dict(),
            }
            for name, r in recipes.items()
        },
        "notes": notes,
        **run,
        "episodes": len(records),
        "episodes_planned": len(jobs),
        "partial": partial,
        "failed": sum(r["status"] == "failed" for r in records),
        "context": run_context(),
        "tables": summary,
        "records": records,
    }
    write_atomic(out_dir / "results.json", json.dumps(result, indent=1).encode())
    write_atomic(out_dir / "results.csv", report.to_csv(summary).encode())
    table = report.format_tables(summary)
    if partial:
        table = f"partial: {len(records)} of {len(jobs)} planned episodes so far\n\n" + table
    write_atomic(out_dir / "table.txt", (table + "\n").encode())
    write_atomic(out_dir / "heatmap.png", report.heatmap_png(summary, title))
    return result
