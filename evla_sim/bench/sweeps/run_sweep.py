"""``evla-bench run``: plan a sweep, execute it (resumably), write its tables and results."""

from __future__ import annotations

import functools
import json
import time
from pathlib import Path

from tqdm.auto import tqdm

from evla_sim.bench.sweeps import report
from evla_sim.bench.sweeps.presets import Preset
from evla_sim.bench.sweeps.sweep import execute, execution_order, plan_jobs, run_job
from evla_sim.provenance import run_context
from evla_sim.records import ResultsFile, write_atomic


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
    """Run (or finish) a sweep into ``out_dir``; returns the summary written to results.json.

    ``label`` names the progress bar (default: the preset's name); the pipeline passes its
    evaluation's name, since two of its evaluations can share one preset.
    """
    from evla_sim.policies import load_recipe
    from evla_sim.policies.recipes import check_recipe

    recipes = {name: load_recipe(name) for name in policies}  # unknown names fail before any work
    for recipe in recipes.values():  # its entry point, checkpoint config and variants' event frames
        check_recipe(recipe, None, [v.event_frame for v in preset.variants])
    if rerun_dir is not None:
        from evla_sim.viz.rerun_io import import_rerun

        import_rerun()  # a missing viz extra is one clear error here, not a failure per episode
    notes = variant_notes(preset, recipes)
    jobs = plan_jobs(preset, policies, tasks, configs, seeds, random_spawns, env_kwargs)
    out_dir = Path(out_dir)
    results = ResultsFile(out_dir / "results.jsonl")
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {str(out_dir)!r} exists and is not a directory")
    if results.path.exists() and not resume:
        raise ValueError(f"{results.path} already exists: pass --resume to finish that run, or choose another --out")
    out_dir.mkdir(parents=True, exist_ok=True)
    plan_path = out_dir / "plan.json"
    plan = {"preset": preset.name, "policies": policies, "jobs": [j.key for j in jobs], "env_kwargs": env_kwargs or {}}
    if resume and plan_path.exists():
        previous = json.loads(plan_path.read_text())
        if previous.get("jobs") != plan["jobs"]:
            raise ValueError(f"{plan_path} describes a different sweep than this command; use another --out")
        if previous.get("env_kwargs", plan["env_kwargs"]) != plan["env_kwargs"]:  # older plans did not record them
            raise ValueError(
                f"{plan_path}: the sweep ran with the env arguments {previous['env_kwargs']}, this command gives "
                f"{plan['env_kwargs']} (--width, --height, --max-episode-steps): a resume must keep them; use another --out"
            )
    write_atomic(plan_path, json.dumps(plan, indent=1).encode())

    done = saved_records(results, jobs, repair=True)
    todo = execution_order([j for j in jobs if j.key not in done])
    bar = tqdm(
        total=len(jobs), initial=len(done), desc=f"{label or preset.name} episodes", unit="ep", disable=not progress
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
    return write_report(out_dir, preset, recipes, notes, jobs, done, run)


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
    """A note per policy that reads no event frame in a preset whose variants change only the
    event frame: its rows under every variant are the same input."""
    return [
        f"{name} reads no event frame: the {len(preset.variants)} variants of preset {preset.name!r} "
        f"({', '.join(v.label for v in preset.variants)}) give it the same input"
        for name, r in recipes.items()
        if r.event_frame is None and len(preset.variants) > 1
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


def report_so_far(
    preset: Preset,
    policies: list[str],
    out_dir: Path,
    *,
    tasks=None,
    configs=None,
    seeds=(0,),
    random_spawns: int = 0,
    env_kwargs: dict | None = None,
) -> dict:
    """Write the report (:func:`write_report`) of the episodes an unfinished sweep in
    ``out_dir`` has saved, running none; the arguments are the sweep's, as for :func:`run_sweep`.

    Raises:
        ValueError: ``out_dir`` holds no results.jsonl, or results of another sweep.
    """
    from evla_sim.policies import load_recipe

    recipes = {name: load_recipe(name) for name in policies}
    jobs = plan_jobs(preset, policies, tasks, configs, seeds, random_spawns, env_kwargs)
    results = ResultsFile(Path(out_dir) / "results.jsonl")
    if not results.path.is_file():
        raise ValueError(f"{results.path} does not exist: no episode of this sweep has run")
    done = saved_records(results, jobs, repair=False)
    return write_report(
        Path(out_dir), preset, recipes, variant_notes(preset, recipes), jobs, done, {"episodes_this_invocation": 0}
    )
