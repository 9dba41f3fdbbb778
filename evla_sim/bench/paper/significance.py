"""The paper's key comparisons, tested on matched episodes rather than read off the tables.

For each evaluation in :data:`COMPARISONS`, each of its rows' variants (an event window, a sensor
constant) and each level of its table (lux, or exposure ms for Tab. 3), two policies are
compared on the episodes both ran (the same task, condition, event-frame variant, fixed
configuration and seed): the mean difference of their partial credit in points (0-100 per
episode; a failed episode scores 0), its 95 % percentile-bootstrap interval, and the two-sided p
of the exact sign-flip test of that difference (:func:`~evla_sim.bench.sweeps.stats.sign_flip_test`:
exact up to 16 non-zero differences, else 20,000 Monte-Carlo sign patterns). Successes of each
are given too. Written by the pipeline's ``tables`` stage as ``benchmarks/results/significance.md``
and ``.json``. The rows a table takes from another sweep of the same preset (``rows_from``: Tab.
4's 2000-event adapter, ``sensitivity``'s default sensor, from ``lowlight``) are compared on that
sweep's episodes. A table of several variants also says, per pair and level, under how many
variants the difference holds at p < 0.05 with the sign it has with the default sensor and
frame; a table with a mean column (Tab. 4, Tab. S4) also gets each pair on all its levels'
episodes at once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from evla_sim.bench.paper.evaluations import EVALUATIONS, condition_level, mildest_first
from evla_sim.bench.sweeps.compare import episode_points
from evla_sim.bench.sweeps.stats import bootstrap_mean_interval, sign_flip_test
from evla_sim.records import write_atomic

PLANS = {plan.name: plan for plan in EVALUATIONS if plan.paper is not None and plan.paper.comparisons}
"""The evaluations whose :class:`~evla_sim.bench.paper.evaluations.PaperTable` names the
(policy, baseline) pairs the paper's claims rest on (Tab. 1 and Tab. 3: the mix policies; Tab. 2:
those trained at 200 lux only; Tab. 4 and Tab. S4: each window's or representation's adapter
against the 2000-event count one)."""
COMPARISONS: dict[str, tuple[tuple[tuple[str, str], ...], str]] = {
    name: (plan.paper.comparisons, plan.paper.unit) for name, plan in PLANS.items()
}
"""Per evaluation: its pairs and its table's unit."""


def borrowed_records(results_dir: Path, name: str) -> list[dict]:
    """The episodes of the rows an evaluation's table takes from other sweeps of the same preset
    (``rows_from``: Tab. 4's 2000-event ``adapter``, or ``sensitivity``'s default-sensor rows, from
    ``lowlight``) at the table's levels, from those sweeps' results.json under ``results_dir``;
    none from a sweep that has not run."""
    plan = PLANS[name]
    out = []
    for policy, source in plan.paper.rows_from.items():
        path = Path(results_dir) / source / "results.json"
        if path.is_file():
            out += [
                r
                for r in json.loads(path.read_text())["records"]
                if r["job"]["policy"] == policy
                and condition_level(r["job"]["condition"], plan.paper.unit) in plan.paper.levels
            ]
    return out


ALPHA = 0.05


def _episode_key(job: dict) -> tuple:
    return job["task"], job["condition"]["label"], job["variant"]["label"], job.get("config"), job["seed"]


def _scores(results: dict, policy: str, unit: str) -> dict[tuple, tuple[float, float, bool]]:
    """{episode key: (level in ``unit``, partial credit in points, success)} of one policy's
    episodes."""
    out = {}
    for record in results["records"]:
        job = record["job"]
        if job["policy"] == policy:
            success = record["status"] == "ok" and bool(record.get("is_success"))
            out[_episode_key(job)] = (condition_level(job["condition"], unit), episode_points(record), success)
    return out


def paired_comparison(results: dict, policy: str, baseline: str, unit: str = "lux", pooled: bool = False) -> list[dict]:
    """One row per level in ``unit`` (lux or exposure ms; mildest first) of ``policy`` against
    ``baseline`` on their matched episodes of one sweep's results.json; with ``pooled``, then one
    row (``level`` None, ``levels`` their count) on the episodes of all levels at once, matched
    on level too: the test of the paper's mean column. Empty when either has no episodes."""
    mine, theirs = _scores(results, policy, unit), _scores(results, baseline, unit)
    by_cell: dict[tuple[str, float], list[tuple]] = {}
    variants: list[str] = []  # in the sweep's order
    for key in sorted(set(mine) & set(theirs), key=str):
        by_cell.setdefault((key[2], mine[key][0]), []).append((mine[key], theirs[key]))
    for record in results["records"]:
        label = record["job"]["variant"]["label"]
        if label not in variants and any(v == label for v, _ in by_cell):
            variants.append(label)

    def row(variant: str, level: float | None, pairs: list[tuple]) -> dict:
        diffs = np.array([a[1] - b[1] for a, b in pairs])
        lo, hi = bootstrap_mean_interval(diffs)
        p, how = sign_flip_test(diffs / 100.0)
        return {
            "policy": policy,
            "baseline": baseline,
            "variant": variant,
            "level": level,
            "unit": unit,
            "n": len(pairs),
            "successes": sum(a[2] for a, _ in pairs),
            "baseline_successes": sum(b[2] for _, b in pairs),
            "difference_points": float(diffs.mean()),
            "ci95_points": [lo, hi],
            "p": p,
            "test": how,
        }

    rows = []
    for variant in variants:
        levels = mildest_first({lv for v, lv in by_cell if v == variant}, unit)
        rows += [row(variant, level, by_cell[(variant, level)]) for level in levels]
        if pooled and len(levels) > 1:
            rows.append(
                {
                    **row(variant, None, [pair for lv in levels for pair in by_cell[(variant, lv)]]),
                    "levels": len(levels),
                }
            )
    return rows


def level_text(row: dict) -> str:
    """A comparison row's level as the tables write it: ``20 lux``, ``100 ms``, or ``all 6 levels``."""
    return f"all {row['levels']} levels" if row["level"] is None else f"{row['level']:g} {row['unit']}"


def compare(results_dir: Path, stale: frozenset[str] = frozenset()) -> dict[str, list[dict]]:
    """Every comparison of :data:`COMPARISONS` whose evaluation has a results.json under
    ``results_dir``, less those whose sweep, or a sweep it takes rows from, is in ``stale`` (its
    policies or plan changed since it ran: a test of the earlier policies would read as one of the
    current ones)."""
    out = {}
    for name, (pairs, unit) in COMPARISONS.items():
        path = Path(results_dir) / name / "results.json"
        if {name, *PLANS[name].paper.rows_from.values()} & stale:
            continue
        if path.is_file():
            results = json.loads(path.read_text())
            own = results["records"]
            merged = {**results, "records": borrowed_records(results_dir, name) + own}
            pooled = PLANS[name].paper.pooled
            rows = [row for a, b in pairs for row in paired_comparison(merged, a, b, unit, pooled)]
            # a variant only the borrowed episodes have is the other sweep's default sensor and frame
            labels = {r["job"]["variant"]["label"] for r in own}
            sources = ", ".join(dict.fromkeys(PLANS[name].paper.rows_from.values()))
            rows = [r if r["variant"] in labels else {**r, "variant": f"default (from {sources})"} for r in rows]
            out[name] = rows
    return out


def survival(rows: list[dict]) -> list[dict]:
    """Per (policy, baseline, level) of a table of several variants: the default row's
    difference and p, and the variants under which the difference keeps its sign at p < ALPHA."""
    out = []
    for key in dict.fromkeys((r["policy"], r["baseline"], r["level"], r["unit"]) for r in rows):
        mine = [r for r in rows if (r["policy"], r["baseline"], r["level"], r["unit"]) == key]
        default = next((r for r in mine if r["variant"].startswith("default")), None)
        others = [r for r in mine if r is not default]
        if default is None or not others:
            continue
        sign = np.sign(default["difference_points"])
        holds = [r["variant"] for r in others if r["p"] < ALPHA and np.sign(r["difference_points"]) == sign]
        out.append(
            {
                "policy": key[0],
                "baseline": key[1],
                "level": key[2],
                "unit": key[3],
                "default_difference_points": default["difference_points"],
                "default_p": default["p"],
                "holds_under": holds,
                "fails_under": [r["variant"] for r in others if r["variant"] not in holds],
            }
        )
    return out


def to_markdown(comparison: dict[str, list[dict]]) -> str:
    lines = [
        "# The key comparisons, tested on matched episodes",
        "",
        "Partial credit difference in points (policy minus baseline, mean over the episodes both ran),",
        "its 95 % bootstrap interval, and the exact sign-flip test's two-sided p;",
        f"**bold**: p < {ALPHA}. Successes as policy / baseline of n.",
        "",
    ]
    for name, rows in comparison.items():
        varied = any(r.get("variant") for r in rows)
        lines += [
            f"## {name}",
            "",
            "| policy | baseline | "
            + ("variant | " if varied else "")
            + "level | successes (of n) | difference (points) | 95 % interval | p |",
        ]
        lines.append("|---|---|---|---|---|---|---|" + ("---|" if varied else ""))
        for r in rows:
            p = f"{r['p']:.3g}" if r["p"] >= ALPHA else f"**{r['p']:.3g}**"
            lines.append(
                f"| `{r['policy']}` | `{r['baseline']}` | "
                + (f"{r.get('variant') or '-'} | " if varied else "")
                + f"{level_text(r)} | {r['successes']} / "
                f"{r['baseline_successes']} (of {r['n']}) | {r['difference_points']:+.1f} | "
                f"{r['ci95_points'][0]:+.1f} .. {r['ci95_points'][1]:+.1f} | {p} |"
            )
        lines.append("")
        for s in survival(rows):
            verdict = (
                "holds under every variant"
                if not s["fails_under"]
                else "does not hold under " + ", ".join(s["fails_under"])
            )
            lines.append(
                f"- `{s['policy']}` against `{s['baseline']}` at {level_text(s)}: default "
                f"{s['default_difference_points']:+.1f} points (p = {s['default_p']:.3g}); at p < {ALPHA} with "
                f"that sign it {verdict} ({len(s['holds_under'])} of "
                f"{len(s['holds_under']) + len(s['fails_under'])})"
            )
        if survival(rows):
            lines.append("")
    return "\n".join(lines)


def write(results_dir: Path, stale: frozenset[str] = frozenset()) -> list[Path]:
    """Write ``significance.md`` and ``.json`` into ``results_dir`` (none when no compared
    evaluation has results), leaving out the ``stale`` sweeps (:func:`compare`)."""
    comparison = compare(results_dir, stale)
    if not comparison:
        return []
    md, js = Path(results_dir) / "significance.md", Path(results_dir) / "significance.json"
    write_atomic(md, to_markdown(comparison).encode())
    write_atomic(js, (json.dumps(comparison, indent=1) + "\n").encode())
    return [md, js]
