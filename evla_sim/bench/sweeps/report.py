"""Tables, heatmaps and CSV of a sweep's records, laid out like the paper's tables:
rows = methods (policy recipe + variant), columns = conditions, cells = mean partial credit in %
with n and a 95 % bootstrap interval."""

from __future__ import annotations

import csv
import io
from collections import OrderedDict
from collections.abc import Callable, Iterable

import numpy as np

from evla_sim.bench.sweeps.stats import bootstrap_mean_interval


def row_label(record: dict) -> str:
    job = record["job"]
    variant = job["variant"]["label"]
    return f"{job['policy']} / {variant}" if variant else job["policy"]


def cell_key(job: dict) -> tuple[str, str, str, str]:
    """The table cell a job belongs to: (task, policy, variant label, condition label)."""
    return job["task"], job["policy"], job["variant"]["label"], job["condition"]["label"]


def group_by_cell(
    records: Iterable[dict], jobs_order: Iterable[dict] = (), key: Callable[[dict], tuple] = cell_key
) -> OrderedDict[tuple, list[dict]]:
    """Records by cell (``key`` of each record's job). Cells come in plan order: those of
    ``jobs_order`` first (an unrun one with no records), then any others in record order."""
    groups: OrderedDict[tuple, list[dict]] = OrderedDict()
    for job in jobs_order:
        groups.setdefault(key(job), [])
    for r in records:
        groups.setdefault(key(r["job"]), []).append(r)
    return groups


def cells(records: list[dict], jobs_order: list[dict]) -> OrderedDict[str, dict]:
    """Per task: {row: {condition: stats}} in plan order. Stats: mean %, interval, n, failed."""
    tables: OrderedDict[str, OrderedDict] = OrderedDict()
    for (task, policy, variant, condition), recs in group_by_cell(records, jobs_order).items():
        row = row_label({"job": {"policy": policy, "variant": {"label": variant}}})
        tables.setdefault(task, OrderedDict()).setdefault(row, OrderedDict())[condition] = recs
    out: OrderedDict[str, dict] = OrderedDict()
    for task, rows in tables.items():
        out[task] = OrderedDict()
        for row, columns in rows.items():
            out[task][row] = OrderedDict()
            for column, recs in columns.items():
                ok = [r["score"] for r in recs if r["status"] == "ok"]
                lo, hi = bootstrap_mean_interval(ok) if ok else (float("nan"), float("nan"))
                out[task][row][column] = {
                    "mean_pct": 100 * float(np.mean(ok)) if ok else float("nan"),
                    "ci95_pct": [100 * lo, 100 * hi],
                    "n": len(ok),
                    "failed": sum(r["status"] == "failed" for r in recs),
                    "success_pct": 100 * float(np.mean([r["is_success"] for r in recs if r["status"] == "ok"]))
                    if ok
                    else float("nan"),
                }
    return out


def format_tables(summary: dict) -> str:
    blocks = []
    for task, rows in summary.items():
        columns = list(next(iter(rows.values())).keys())
        width = max(22, *(len(c) + 2 for c in columns))
        label_w = max(16, *(len(r) + 2 for r in rows))
        lines = [
            f"{task}: partial credit % (n, 95% CI)",
            f"{'method':<{label_w}}" + "".join(f"{c:>{width}}" for c in columns) + f"{'average':>10}",
        ]
        for row, stats in rows.items():
            text = []
            for c in columns:
                s = stats[c]
                cell = (
                    f"{s['mean_pct']:.0f} (n={s['n']}, {s['ci95_pct'][0]:.0f}-{s['ci95_pct'][1]:.0f})"
                    if s["n"]
                    else "-"
                )
                if s["failed"]:
                    cell += f" [{s['failed']} failed]"
                text.append(f"{cell:>{width}}")
            means = [stats[c]["mean_pct"] for c in columns if stats[c]["n"]]
            avg = f"{np.mean(means):.1f}" if means else "-"
            lines.append(f"{row:<{label_w}}" + "".join(text) + f"{avg:>10}")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def format_failures(records: list[dict], limit: int = 5) -> str:
    """The failed episodes' reasons for the console, one line per distinct reason (the first
    line of its error) with how many episodes it failed, the most frequent first, at most
    ``limit`` lines then a count of the rest; empty if none failed."""
    reasons: dict[str, int] = {}
    for record in records:
        if record.get("status") == "failed":
            text = str(record.get("error") or "no error recorded").strip()
            first = text.splitlines()[0] if text else "no error recorded"
            reasons[first] = reasons.get(first, 0) + 1
    ranked = sorted(reasons.items(), key=lambda item: -item[1])
    lines = [f"  {n} episode{'s' if n > 1 else ''}: {reason}" for reason, n in ranked[:limit]]
    if len(ranked) > limit:
        lines.append(f"  ... and {len(ranked) - limit} other reasons (results.jsonl: each failed record's 'error')")
    return "\n".join(["failed episodes, by reason:", *lines]) if lines else ""


def to_csv(summary: dict) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(
        ["task", "method", "condition", "mean_score_pct", "ci95_low_pct", "ci95_high_pct", "n", "failed", "success_pct"]
    )
    for task, rows in summary.items():
        for row, columns in rows.items():
            for column, s in columns.items():
                writer.writerow(
                    [
                        task,
                        row,
                        column,
                        f"{s['mean_pct']:.2f}",
                        f"{s['ci95_pct'][0]:.2f}",
                        f"{s['ci95_pct'][1]:.2f}",
                        s["n"],
                        s["failed"],
                        f"{s['success_pct']:.2f}",
                    ]
                )
    return buf.getvalue()


def heatmap_png(summary: dict, title: str) -> bytes:
    """A colour-coded table per task (red 0 % .. green 100 %), as PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_tasks = len(summary)
    sizes = [(len(rows), len(next(iter(rows.values())))) for rows in summary.values()]
    height = sum(1.2 + 0.45 * r for r, _ in sizes)
    width = max(4 + 1.3 * c for _, c in sizes)
    fig, axes = plt.subplots(n_tasks, 1, figsize=(width, height), squeeze=False)
    for ax, (task, rows) in zip(axes[:, 0], summary.items()):
        columns = list(next(iter(rows.values())).keys())
        values = np.array([[rows[r][c]["mean_pct"] for c in columns] for r in rows])
        ax.imshow(values, cmap="RdYlGn", vmin=0, vmax=100, aspect="auto")
        ax.set_xticks(range(len(columns)), columns)
        ax.set_yticks(range(len(rows)), list(rows))
        for i, r in enumerate(rows):
            for j, c in enumerate(columns):
                s = rows[r][c]
                text = f"{s['mean_pct']:.0f}\nn={s['n']}" if s["n"] else "-"
                ax.text(j, i, text, ha="center", va="center", fontsize=8)
        ax.set_title(task, fontsize=10)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
