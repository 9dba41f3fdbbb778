"""``evla-bench compare NEW BASELINE``: a regression gate for CI between two ``evla-bench run`` results.

Usage::

    evla-bench compare runs/ci benchmarks/results/main      # exit 1 if any cell regressed
    evla-bench compare runs/ci/results.json base.json --threshold 5 --alpha 0.01
    evla-bench compare runs/ci benchmarks/results/main --fail-on-missing \\
        --markdown "$GITHUB_STEP_SUMMARY" --json compare.json

NEW and BASELINE are each a run folder (``results.json``, or while a run is unfinished its
``results.jsonl``), a ``results.json`` file or a ``results.jsonl`` file.

What is compared
    Cells: task x policy x variant x condition, as in the run's tables. The policy of a cell is the
    recipe's name; a policy given as a path of a recipe file (``/tmp/x/scripted_expert.json``) counts
    as its file stem (``scripted_expert``), so an edited recipe compares against the baseline's cell.
    A cell's figure is its mean partial credit in points (percentage points of partial credit, 0-100;
    each episode's ``score`` in [0, 1] times 100). A failed episode (status ``failed``) counts as 0
    points and is reported (the number per side). The difference is NEW - BASELINE, in points.

The test (two-sided, of "NEW and BASELINE score alike")
    Paired, when at least one episode of the cell is in both sides: episodes are matched by
    (configuration, seed) (random spawns, configuration null, by seed) and the test is the
    sign-flip permutation test of the mean paired difference: exact enumeration of all 2^m sign
    patterns of the m non-zero differences when m <= 16, else 20,000 fixed-seed Monte-Carlo sign
    patterns (p = (hits + 1) / 20,001). Identical scores give p = 1. Unmatched episodes are left out
    of a paired test (the test column names the number of pairs); the difference the verdict reads
    is always that of the two cell means, over all episodes.
    Unpaired, when no episode matches: the permutation test of the difference of means, exact over
    all splits when there are at most 65,536, else 20,000 fixed-seed Monte-Carlo splits.
    The smallest p a paired test can give is 2 / 2^pairs: at least 6 paired episodes (5 for
    alpha 0.1) are needed before any verdict but "no evidence" is possible; such cells are counted
    in the summary. With the 10 fixed configurations, a collapse from 100 to 0 points gives the
    exact p = 2/1024 = 0.002, while one episode's change gives p = 1.

Verdict per cell
    ``regressed`` when difference <= -threshold AND p < alpha; ``improved`` when difference >=
    +threshold AND p < alpha; otherwise ``no evidence``. Defaults: ``--threshold 10`` (points) and
    ``--alpha 0.05``. A cell in only one side is listed (``only in baseline`` / ``only in new``);
    it fails the gate only with ``--fail-on-missing`` and only when it is missing from NEW.

Exit codes
    0: no cell regressed (the gate passes); 1: a cell regressed, or with ``--fail-on-missing`` a
    baseline cell is missing from NEW; 2: bad input (a missing or unreadable path, a file that is no
    ``evla-bench run`` result, a bad ``--threshold`` or ``--alpha``), with ``evla-bench: error: ...``.

Output: a plain-text table on stdout and a summary line; ``--markdown FILE`` writes the same table
as Markdown (e.g. to ``$GITHUB_STEP_SUMMARY``; the file is overwritten), ``--json FILE`` the
comparison as JSON.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from evla_sim.bench.sweeps.report import group_by_cell
from evla_sim.bench.sweeps.stats import MONTE_CARLO_RESAMPLES, MONTE_CARLO_SEED, permutation_test, sign_flip_test

DEFAULT_THRESHOLD_POINTS = 10.0
DEFAULT_ALPHA = 0.05

VERDICTS = ("regressed", "improved", "no evidence", "only in baseline", "only in new")


class CompareInputError(ValueError):
    """A side of the comparison is missing or is not an ``evla-bench run`` result."""


def verdict(difference_points: float, p: float, threshold_points: float, alpha: float) -> str:
    if p < alpha and difference_points <= -threshold_points:
        return "regressed"
    if p < alpha and difference_points >= threshold_points:
        return "improved"
    return "no evidence"


# ---------------------------------------------------------------- input


def recipe_name(policy: str) -> str:
    """A cell's policy: the recipe's name; a recipe file path counts as its file stem (the name
    :func:`evla_sim.policies.load_recipe` requires the file to declare)."""
    return Path(policy).stem if policy.endswith(".json") else policy


def compare_key(job: dict) -> tuple[str, str, str, str]:
    """(task, recipe name, variant label, condition label)."""
    return job["task"], recipe_name(job["policy"]), job["variant"]["label"], job["condition"]["label"]


def load_records(path: str | Path) -> tuple[Path, list[dict]]:
    """The records of a run: a run folder, its results.json or its results.jsonl. Returns the
    file read and its records, each checked for the fields the comparison reads.

    Raises:
        CompareInputError: naming the path and what is wrong with it.
    """
    path = Path(path)
    if not path.exists():
        raise CompareInputError(f"{str(path)!r} does not exist")
    if path.is_dir():
        for name in ("results.json", "results.jsonl"):
            if (path / name).is_file():
                path = path / name
                break
        else:
            raise CompareInputError(
                f"{str(path)!r} holds no results.json or results.jsonl: not an evla-bench run folder"
            )
    if path.suffix == ".jsonl":
        from evla_sim.records import ResultsFile

        try:
            records = list(ResultsFile(path).load().values())
        except (ValueError, UnicodeDecodeError) as err:
            raise CompareInputError(f"{str(path)!r} is not an evla-bench run result: {err}") from None
    else:
        try:
            result = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as err:
            raise CompareInputError(f"{str(path)!r} is not an evla-bench run result: not JSON ({err})") from None
        if (
            not isinstance(result, dict)
            or result.get("benchmark") != "run"
            or not isinstance(result.get("records"), list)
        ):
            what = result.get("benchmark") if isinstance(result, dict) else type(result).__name__
            raise CompareInputError(
                f"{str(path)!r} is not an evla-bench run result (want benchmark 'run' with records; got {what!r})"
            )
        records = result["records"]
    if not records:
        raise CompareInputError(f"{str(path)!r} holds no episode records")
    for number, record in enumerate(records, start=1):
        problem = _record_problem(record)
        if problem:
            where = record.get("key") if isinstance(record, dict) and record.get("key") else f"record {number}"
            raise CompareInputError(f"{str(path)!r} is not an evla-bench run result: {where}: {problem}")
    return path, records


def _record_problem(record) -> str | None:
    if not isinstance(record, dict):
        return "not an object"
    if record.get("status") not in ("ok", "failed"):
        return f"status {record.get('status')!r} (want 'ok' or 'failed')"
    job = record.get("job")
    if not isinstance(job, dict):
        return f"job {job!r} (want the job object of evla-bench run)"
    try:
        parts = compare_key(job)
        config, seed = job["config"], job["seed"]
    except KeyError as err:
        return f"job lacks {err}"
    except (TypeError, AttributeError):
        return "malformed job (variant and condition must be objects with a label)"
    if not all(isinstance(p, str) for p in parts):
        return "task, policy, variant and condition labels must be strings"
    if not (config is None or isinstance(config, int)) or not isinstance(seed, int):
        return f"config {config!r} / seed {seed!r} (want an integer or null / an integer)"
    if record["status"] == "ok":
        score = record.get("score")
        if isinstance(score, bool) or not isinstance(score, (int, float)) or not 0.0 <= score <= 1.0:
            return f"score {score!r} (want a number in [0, 1])"
    return None


def _episodes(records: list[dict], path: Path) -> dict[tuple, dict[tuple, dict]]:
    """Per cell: episode (config, seed) -> record."""
    out: dict[tuple, dict[tuple, dict]] = {}
    for cell, recs in group_by_cell(records, key=compare_key).items():
        episodes: dict[tuple, dict] = {}
        for r in recs:
            place = (r["job"]["config"], r["job"]["seed"])
            if place in episodes:
                raise CompareInputError(
                    f"{str(path)!r} holds episode config={place[0]} seed={place[1]} of cell {_cell_name(cell)} "
                    f"twice ({episodes[place]['job']['policy']!r} and {r['job']['policy']!r}): "
                    "cells are matched by recipe name"
                )
            episodes[place] = r
        out[cell] = episodes
    return out


def episode_points(record: dict) -> float:
    """An episode's partial credit in points (0-100); a failed episode scores 0."""
    return 100.0 * float(record["score"]) if record["status"] == "ok" else 0.0


def _settings(episodes: dict[tuple, dict]) -> set[str]:
    """What else decides an episode besides its cell labels: lux, exposure, event frame, env kwargs."""
    return {
        json.dumps([r["job"].get("condition"), r["job"].get("variant"), r["job"].get("env_kwargs")], sort_keys=True)
        for r in episodes.values()
    }


# ---------------------------------------------------------------- comparison


def compare_records(
    new: list[dict],
    baseline: list[dict],
    threshold_points: float = DEFAULT_THRESHOLD_POINTS,
    alpha: float = DEFAULT_ALPHA,
    new_path: Path = Path("NEW"),
    baseline_path: Path = Path("BASELINE"),
) -> dict:
    """The comparison of two runs' records, cell by cell (see the module docstring)."""
    if not (threshold_points >= 0 and math.isfinite(threshold_points)):
        raise ValueError(f"threshold must be a finite number of points >= 0; got {threshold_points!r}")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1); got {alpha!r}")
    new_cells, base_cells = _episodes(new, new_path), _episodes(baseline, baseline_path)
    order = list(base_cells) + [c for c in new_cells if c not in base_cells]
    rows, notes = [], []
    for cell in order:
        task, policy, variant, condition = cell
        row = {"task": task, "policy": policy, "variant": variant, "condition": condition}
        sides = {}
        for side, cells in (("baseline", base_cells), ("new", new_cells)):
            episodes = cells.get(cell)
            if episodes is None:
                sides[side] = None
                continue
            points = [episode_points(r) for r in episodes.values()]
            sides[side] = {
                "mean_points": float(np.mean(points)),
                "n": len(points),
                "failed": sum(r["status"] == "failed" for r in episodes.values()),
            }
        row.update(sides)
        if sides["baseline"] is None or sides["new"] is None:
            row.update(
                difference_points=None,
                test=None,
                pairs=0,
                p=None,
                underpowered=None,
                verdict="only in new" if sides["baseline"] is None else "only in baseline",
            )
            rows.append(row)
            continue
        new_eps, base_eps = new_cells[cell], base_cells[cell]
        if _settings(new_eps) != _settings(base_eps):
            notes.append(
                f"cell {_cell_name(cell)}: the sides ran with different settings (lux, exposure, event frame "
                "or env kwargs): the comparison may not be like for like"
            )
        difference = sides["new"]["mean_points"] - sides["baseline"]["mean_points"]
        paired = [place for place in base_eps if place in new_eps]
        if paired:
            diffs = [(episode_points(new_eps[k]) - episode_points(base_eps[k])) / 100.0 for k in paired]
            p, how = sign_flip_test(diffs)
            test = f"paired sign-flip, {how}"
            smallest_p = 2.0 ** (1 - len(paired))
        else:
            p, how = permutation_test(
                [episode_points(r) / 100.0 for r in new_eps.values()],
                [episode_points(r) / 100.0 for r in base_eps.values()],
            )
            test = f"unpaired permutation, {how}"
            n1, n2 = len(new_eps), len(base_eps)
            smallest_p = (2.0 if n1 == n2 else 1.0) / math.comb(n1 + n2, n1)
            if how != "exact":
                smallest_p = max(smallest_p, 1 / (MONTE_CARLO_RESAMPLES + 1))
        row.update(
            difference_points=difference,
            test=test,
            pairs=len(paired),
            p=p,
            underpowered=bool(smallest_p >= alpha),
            verdict=verdict(difference, p, threshold_points, alpha),
        )
        rows.append(row)
    counts = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    return {
        "benchmark": "compare",
        "new": str(new_path),
        "baseline": str(baseline_path),
        "threshold_points": threshold_points,
        "alpha": alpha,
        "units": "points = percentage points of partial credit (episode score x 100); failed episodes count as 0",
        "monte_carlo": {"resamples": MONTE_CARLO_RESAMPLES, "seed": MONTE_CARLO_SEED},
        "cells": rows,
        "counts": counts,
        "underpowered": sum(bool(r["underpowered"]) for r in rows),
        "notes": notes,
    }


def compare_paths(
    new: str | Path,
    baseline: str | Path,
    threshold_points: float = DEFAULT_THRESHOLD_POINTS,
    alpha: float = DEFAULT_ALPHA,
) -> dict:
    """Load both sides (:func:`load_records`) and compare them (:func:`compare_records`)."""
    new_path, new_records = load_records(new)
    base_path, base_records = load_records(baseline)
    return compare_records(new_records, base_records, threshold_points, alpha, new_path, base_path)


def _cell_name(cell: tuple[str, str, str, str]) -> str:
    task, policy, variant, condition = cell
    return " | ".join((task, policy, variant or "-", condition))


def labels(row: dict) -> tuple[str, str, str, str]:
    """A compared cell's (task, policy, variant, condition) for display ("-": no variant)."""
    return row["task"], row["policy"], row["variant"] or "-", row["condition"]


def failures(result: dict, fail_on_missing: bool = False) -> list[str]:
    """Why the gate fails (empty: it passes)."""
    reasons = [f"{_cell_name(labels(r))}: regressed" for r in result["cells"] if r["verdict"] == "regressed"]
    if fail_on_missing:
        reasons += [
            f"{_cell_name(labels(r))}: missing in new" for r in result["cells"] if r["verdict"] == "only in baseline"
        ]
    return reasons


def exit_code(result: dict, fail_on_missing: bool = False) -> int:
    return 1 if failures(result, fail_on_missing) else 0


# ---------------------------------------------------------------- output
