"""The paper's key comparisons, tested on matched episodes rather than read off the tables.

For each evaluation in :data:`COMPARISONS`, each of its rows' variants (an event window, a sensor
constant) and each level of its table (lux, or exposure ms for Tab. 3), two policies are
compared on the
episodes both ran (the same task, condition, event-frame variant, fixed configuration and seed):
the mean difference of their partial credit in points (0-100 per episode; a failed episode
scores 0), its 95 % percentile-bootstrap interval, and the two-sided p of the exact sign-flip
test of that difference (:func:`~evla_sim.bench.sweeps.stats.sign_flip_test`: exact up to 16
non-zero differences, else 20,000 Monte-Carlo sign patterns). Successes of each are given too.
Written by the pipeline's ``tables`` stage as ``benchmarks/results/significance.md`` and ``.json``.
A table of several variants also says, per pair and level, under how many variants the
difference holds at p < 0.05 with the sign it has with the default sensor and frame (the
rows its ``rows_from`` evaluation scored, e.g. ``sensitivity``'s from ``lowlight``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from evla_sim.bench.paper.evaluations import EVALUATIONS, condition_level, mildest_first
from evla_sim.bench.sweeps.compare import episode_points
from evla_sim.bench.sweeps.stats import bootstrap_mean_interval, sign_flip_test
from evla_sim.records import write_atomic

COMPARISONS: dict[str, tuple[tuple[tuple[str, str], ...], str]] = {
    plan.name: (plan.paper.comparisons, plan.paper.unit)
    for plan in EVALUATIONS
    if plan.paper is not None and plan.paper.comparisons
}
"""Per evaluation: the (policy, baseline) pairs the paper's claims rest on (Tab. 1 and Tab. 3:
the mix policies; Tab. 2: those trained at 200 lux only) and its table's unit, from its
:class:`~evla_sim.bench.paper.evaluations.PaperTable`."""
DEFAULT_ROWS: dict[str, tuple[str, tuple[float, ...]]] = {
    plan.name: (next(iter(plan.paper.rows_from.values())), plan.paper.levels)
    for plan in EVALUATIONS
    if plan.paper is not None and plan.paper.comparisons and plan.paper.rows_from
}
"""Per evaluation of several variants: the evaluation whose episodes are its default row (the
default sensor and event frame), and the levels it compares there."""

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


def paired_comparison(results: dict, policy: str, baseline: str, unit: str = "lux") -> list[dict]:
    """One row per level in ``unit`` (lux or exposure ms; mildest first) of ``policy`` against
    ``baseline`` on their matched episodes of one sweep's results.json; empty when either has no
    episodes."""
    mine, theirs = _scores(results, policy, unit), _scores(results, baseline, unit)
    by_cell: dict[tuple[str, float], list[tuple]] = {}
    variants: list[str] = []  # in the sweep's order
    for key in sorted(set(mine) & set(theirs), key=str):
        by_cell.setdefault((key[2], mine[key][0]), []).append((mine[key], theirs[key]))
    for record in results["records"]:
        label = record["job"]["variant"]["label"]
        if label not in variants and any(v == label for v, _ in by_cell):
            variants.append(label)
    rows = []
    for variant, level in (
        (v, lv) for v in variants for lv in mildest_first({lv for u, lv in by_cell if u == v}, unit)
    ):
        pairs = by_cell[(variant, level)]
        diffs = np.array([a[1] - b[1] for a, b in pairs])
        lo, hi = bootstrap_mean_interval(diffs)
        p, how = sign_flip_test(diffs / 100.0)
        rows.append(
            {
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
        )
    return rows


def compare(results_dir: Path) -> dict[str, list[dict]]:
    """Every comparison of :data:`COMPARISONS` whose evaluation has a results.json under
    ``results_dir``."""
    out = {}
    for name, (pairs, unit) in COMPARISONS.items():
        path = Path(results_dir) / name / "results.json"
        if path.is_file():
            results = json.loads(path.read_text())
            rows = [row for a, b in pairs for row in paired_comparison(results, a, b, unit)]
            if name in DEFAULT_ROWS:
                source, levels = DEFAULT_ROWS[name]
                source_path = Path(results_dir) / source / "results.json"
                if source_path.is_file():
                    default = json.loads(source_path.read_text())
                    found = [
                        r for a, b in pairs for r in paired_comparison(default, a, b, unit) if r["level"] in levels
                    ]
                    rows = [{**r, "variant": f"default (from {source})"} for r in found] + rows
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
                + f"{r['level']:g} {r['unit']} | {r['successes']} / "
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
                f"- `{s['policy']}` against `{s['baseline']}` at {s['level']:g} {s['unit']}: default "
                f"{s['default_difference_points']:+.1f} points (p = {s['default_p']:.3g}); at p < {ALPHA} with "
                f"that sign it {verdict} ({len(s['holds_under'])} of "
                f"{len(s['holds_under']) + len(s['fails_under'])})"
            )
        if survival(rows):
            lines.append("")
    return "\n".join(lines)


def write(results_dir: Path) -> list[Path]:
    """Write ``significance.md`` and ``.json`` into ``results_dir`` (none when no compared
    evaluation has results)."""
    comparison = compare(results_dir)
    if not comparison:
        return []
    md, js = Path(results_dir) / "significance.md", Path(results_dir) / "significance.json"
    write_atomic(md, to_markdown(comparison).encode())
    write_atomic(js, (json.dumps(comparison, indent=1) + "\n").encode())
    return [md, js]
