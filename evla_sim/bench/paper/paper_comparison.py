"""The sim's tables beside the paper's: success rates of "E-VLA: Event-Augmented
Vision-Language-Action Model for Dark and Blurred Scenes" (Pick-Place, 20 trials per cell:
Tab. 1, Tab. 2, Tab. 3, Tab. 4, Tab. S1, Tab. S4 and the augmentation ablation) next to what
``benchmarks/results/<evaluation>/results.json`` measured, with 95 % Wilson intervals of the
sim's success rate, its partial credit, and the level (illuminance, or exposure for Tab. 3) at
which each method falls below 50 % success (linear between the two levels that bracket it),
with a 95 % parametric-bootstrap interval for the sim's (:func:`below_half_interval`).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np

from evla_sim.bench.paper.evaluations import EVALUATIONS, condition_level, mildest_first
from evla_sim.bench.sweeps.stats import wilson_interval
from evla_sim.records import write_atomic

PAPER: dict[str, dict] = {
    plan.name: {
        "title": plan.paper.title,
        "levels": plan.paper.levels,
        "unit": plan.paper.unit,
        "rows": plan.paper.rows,
        "rows_from": plan.paper.rows_from,
    }
    for plan in EVALUATIONS
    if plan.paper is not None
}
"""Per evaluation: its title, levels in its unit (lux, or exposure ms) and rows ``{sim row:
(paper label, paper success % per level or None)}``; ``rows_from`` names rows scored by another
evaluation's sweep (each from its :class:`~evla_sim.bench.paper.evaluations.PaperTable`)."""


def measured_cells(results: dict, unit: str = "lux") -> dict[str, dict[float, dict]]:
    """{row: {level: {"n", "successes", "success_pct", "ci95_pct", "partial_pct"}}} of a sweep's
    results.json (one task), each condition at its level in ``unit`` (lux, or exposure ms);
    failed episodes count as unsuccessful with score 0."""
    cells: dict[str, dict[float, list]] = {}
    for rec in results["records"]:
        job = rec["job"]
        row = f"{job['policy']} / {job['variant']['label']}" if job["variant"]["label"] else job["policy"]
        cells.setdefault(row, {}).setdefault(condition_level(job["condition"], unit), []).append(rec)
    out: dict[str, dict[float, dict]] = {}
    for row, by_level in cells.items():
        out[row] = {}
        for level, recs in by_level.items():
            n = len(recs)
            wins = sum(bool(r.get("is_success")) and r["status"] == "ok" for r in recs)
            lo, hi = wilson_interval(wins, n)
            out[row][level] = {
                "n": n,
                "successes": wins,
                "success_pct": 100.0 * wins / n,
                "ci95_pct": [100.0 * lo, 100.0 * hi],
                "partial_pct": 100.0 * sum(r["score"] if r["status"] == "ok" else 0.0 for r in recs) / n,
            }
    return out


def below_half(curve: dict[float, float], unit: str = "lux") -> dict:
    """Where a success curve ``{level: success %}`` first falls below 50 % going harsher (darker
    in lux, longer in exposure ms): ``{"level": interpolated level or None, "between": [milder,
    harsher] or None, "note": text}``."""
    levels = mildest_first(curve, unit)
    if not levels:
        return {"level": None, "between": None, "note": "no levels"}
    crossing = _crossing([curve[level] for level in levels])
    if crossing == "before":
        return {"level": None, "between": None, "note": f"below 50 % already at {levels[0]:g} {unit}"}
    if crossing == "never":
        return {"level": None, "between": None, "note": f"at or above 50 % through {levels[-1]:g} {unit}"}
    k, fraction = crossing
    mild, harsh = levels[k], levels[k + 1]
    level = mild + fraction * (harsh - mild)
    return {"level": level, "between": [mild, harsh], "note": f"~{level:.0f} {unit} (between {mild:g} and {harsh:g})"}


BOOTSTRAP_DRAWS = 2000
BOOTSTRAP_SEED = 0
"""The break-point interval's resamples and generator seed (the same table on every run)."""


def _crossing(success_pct: list[float]) -> tuple[int, float] | str:
    """Where a curve (success % per level, mildest first) first falls below 50 %: (k, the
    fraction of the way from level k to level k + 1), ``"before"`` when it is below 50 % already
    at the mildest level, ``"never"`` when it never falls below."""
    if success_pct[0] < 50:
        return "before"
    for k, (mild, harsh) in enumerate(itertools.pairwise(success_pct)):
        if harsh < 50:
            return k, (mild - 50) / (mild - harsh)
    return "never"


def _crossing_position(success_pct: list[float]) -> float:
    """:func:`_crossing` as one position along the levels, for percentiles: k + fraction; -0.5
    for ``"before"``, len - 0.5 for ``"never"``."""
    crossing = _crossing(success_pct)
    if crossing == "before":
        return -0.5
    if crossing == "never":
        return len(success_pct) - 0.5
    return crossing[0] + crossing[1]


def _level_at(levels: list[float], position: float) -> float:
    """The level at a crossing ``position`` inside the curve (0 <= position <= len - 1), linear
    between the two levels that bracket it."""
    k = min(int(position), len(levels) - 2)
    return float(levels[k] + (position - k) * (levels[k + 1] - levels[k]))


def below_half_interval(cells: dict[float, dict], unit: str = "lux") -> dict | None:
    """95 % interval of where the sim's curve falls below 50 % (:func:`below_half`), from
    ``cells`` ({level: {"n", "successes"}}, :func:`measured_cells`): each level's success count
    redrawn :data:`BOOTSTRAP_DRAWS` times from a binomial with the cell's n and success rate (a
    parametric bootstrap over the episodes, each level independent), the crossing found on every
    redrawn curve, and its 2.5 and 97.5 percentiles mapped back to levels.

    Returns ``{"range": [low, high] or None at an open end, "note": text}``; an open end is a
    crossing before the mildest level or past the harshest. None for fewer than two levels."""
    levels = mildest_first(cells, unit)
    if len(levels) < 2:
        return None
    n = np.array([cells[lv]["n"] for lv in levels])
    rate = np.array([cells[lv]["successes"] for lv in levels]) / np.maximum(n, 1)
    draws = np.random.default_rng(BOOTSTRAP_SEED).binomial(n, rate, size=(BOOTSTRAP_DRAWS, len(levels)))
    positions = [_crossing_position(list(100.0 * d / np.maximum(n, 1))) for d in draws]
    ends, words = [], []
    for q in np.quantile(positions, [0.025, 0.975]):
        if q < 0:
            ends.append(None)
            words.append(f"before {levels[0]:g}")
        elif q > len(levels) - 1:
            ends.append(None)
            words.append(f"past {levels[-1]:g}")
        else:
            ends.append(_level_at(levels, q))
            words.append(f"{ends[-1]:.0f}")
    span = words[0] if words[0] == words[1] else f"{words[0]} to {words[1]}"
    return {"range": ends, "note": f"95 %: {span} {unit}"}


def _fmt(v) -> str:
    return "-" if v is None else f"{v:g}"


def compare_evaluation(name: str, results: dict, where: str, borrowed: dict | None = None) -> dict:
    """One evaluation of PAPER (``name``) against a sweep's ``results`` (its results.json),
    found at ``where`` (a path, for the report); ``borrowed`` adds rows measured by other sweeps
    (:func:`measured_cells` of them, by row)."""
    paper = PAPER[name]
    unit = paper["unit"]
    cells = {**measured_cells(results, unit), **(borrowed or {})}
    rows = []
    for row, (paper_label, paper_values) in paper["rows"].items():
        sim = cells.get(row, {})
        paper_curve = dict(zip(paper["levels"], paper_values)) if paper_values else {}
        rows.append(
            {
                "row": row,
                "paper_label": paper_label,
                "paper_success_pct": {str(k): v for k, v in paper_curve.items()},
                "sim": {f"{level:g}": sim[level] for level in mildest_first(sim, unit)},
                "sim_below_half": {
                    **below_half({level: c["success_pct"] for level, c in sim.items()}, unit),
                    "interval": below_half_interval(sim, unit),
                },
                "paper_below_half": below_half({k: v for k, v in paper_curve.items() if v is not None}, unit),
            }
        )
    return {
        "title": paper["title"],
        "levels": list(paper["levels"]),
        "unit": unit,
        "rows": rows,
        "results": where,
        "commit": results["context"].get("git_commit"),
        "episodes": results.get("episodes"),
        "episodes_planned": results.get("episodes_planned"),
        "partial": bool(results.get("partial", False)),
    }


def compare(results_dir: Path, stale: frozenset[str] = frozenset()) -> dict:
    """The comparison of every evaluation in PAPER whose results.json exists in
    ``results_dir/<evaluation>/``; those named in ``stale`` (their policies or plan changed since
    the sweep ran) are marked so."""
    out = {}
    for name, paper in PAPER.items():
        path = Path(results_dir) / name / "results.json"
        if not path.is_file():
            continue
        borrowed, where = {}, f"benchmarks/results/{name}/"
        for row, source in paper.get("rows_from", {}).items():
            source_path = Path(results_dir) / source / "results.json"
            if source_path.is_file():
                borrowed[row] = measured_cells(json.loads(source_path.read_text()), paper["unit"]).get(row, {})
                where += f"; row {row} from benchmarks/results/{source}/"
        out[name] = {**compare_evaluation(name, json.loads(path.read_text()), where, borrowed), "stale": name in stale}
    return out


def to_markdown(comparison: dict) -> str:
    blocks = [
        "# The sim's tables beside the paper's (Pick-Place success %)",
        "",
        (
            "Each sim cell: success % of its episodes (the fixed configurations x seeds of the run), its 95 % Wilson "
            "interval, the mean partial credit (pick 50 % + place 50 %) and the number of episodes n. Paper cells: success % of 20 "
            "real trials. `< 50 %` gives where each curve first falls below 50 % success going darker (or, "
            "for blur, to longer exposures), linear between the two bracketing levels; for the sim, with its 95 % "
            "interval from a parametric bootstrap of the episodes (each level's successes redrawn 2000 times)."
        ),
    ]
    for table in comparison.values():
        levels, unit = table["levels"], table["unit"]
        blocks += [
            "",
            f"## {table['title']}",
            "",
            f"results: `{table['results']}` (commit {table['commit']})",
            "",
        ]
        if table.get("stale"):
            blocks += [
                (
                    "**Stale:** a policy or the plan of this sweep changed since it ran (`evla-bench pipeline "
                    "--status`), so its own rows are the earlier policies' until the pipeline's evaluate stage runs "
                    "it again."
                ),
                "",
            ]
        if table.get("partial"):
            blocks += [
                (
                    f"**Partial:** {table['episodes']} of the {table['episodes_planned']} planned episodes so far "
                    "(the resumable sweep continues with the next `evla-bench pipeline`); a cell's n says how many "
                    "it holds."
                ),
                "",
            ]
        blocks.append("| method | | " + " | ".join(f"{lv:g} {unit}" for lv in levels) + " | < 50 % |")
        blocks.append("|---|---|" + "---|" * (len(levels) + 1))
        for row in table["rows"]:
            paper = row["paper_success_pct"]
            if paper:
                cells = " | ".join(_fmt(paper.get(str(lv))) for lv in levels)
                blocks.append(f"| {row['paper_label']} | paper | {cells} | {row['paper_below_half']['note']} |")
            sim_cells = []
            for lv in levels:
                c = row["sim"].get(f"{lv:g}")
                sim_cells.append(
                    "-"
                    if c is None
                    else f"{c['success_pct']:.0f} [{c['ci95_pct'][0]:.0f}-{c['ci95_pct'][1]:.0f}] ({c['partial_pct']:.0f}) n={c['n']}"
                )
            half = row["sim_below_half"]
            note = half["note"] + (f"; {half['interval']['note']}" if half.get("interval") else "")
            blocks.append(f"| {row['row']} | sim | {' | '.join(sim_cells)} | {note} |")
    return "\n".join(blocks) + "\n"


def write(results_dir: Path, stale: frozenset[str] = frozenset()) -> list[Path]:
    """Write ``paper_comparison.md`` and ``.json`` into ``results_dir``, the evaluations named in
    ``stale`` marked stale; returns their paths (none when no evaluation has results yet)."""
    comparison = compare(results_dir, stale)
    if not comparison:
        return []
    md, js = Path(results_dir) / "paper_comparison.md", Path(results_dir) / "paper_comparison.json"
    write_atomic(md, to_markdown(comparison).encode())
    write_atomic(js, (json.dumps(comparison, indent=1) + "\n").encode())
    return [md, js]
