"""The tables of ``evla-bench compare``: plain text for the terminal, Markdown for CI job
summaries, from the comparison :func:`evla_sim.bench.sweeps.compare.compare_records` returns."""

from __future__ import annotations

from evla_sim.bench.sweeps.compare import failures, labels

UNITS_LINE = "Partial credit in points (0-100; failed episodes count as 0); difference = new - baseline."
COLUMNS = ("task", "policy", "variant", "condition", "baseline (n)", "new (n)", "difference", "test", "p", "verdict")


def _side_text(side: dict | None) -> str:
    if side is None:
        return "-"
    text = f"{side['mean_points']:.1f} (n={side['n']}"
    return text + (f", {side['failed']} failed)" if side["failed"] else ")")


def table_rows(result: dict) -> list[tuple[str, ...]]:
    """The table's rows as text, one per cell, in :data:`COLUMNS` order (shared by both formats)."""
    rows = []
    for r in result["cells"]:
        if r["difference_points"] is None:
            diff = test = p = "-"
        else:
            diff = f"{r['difference_points']:+.1f}"
            test = f"{r['test']} ({r['pairs']} pairs)" if r["pairs"] else r["test"]
            p = f"{r['p']:.3g}"
        rows.append((*labels(r), _side_text(r["baseline"]), _side_text(r["new"]), diff, test, p, r["verdict"]))
    return rows


def summary_line(result: dict, fail_on_missing: bool = False) -> str:
    c = result["counts"]
    compared = c["regressed"] + c["improved"] + c["no evidence"]
    failing = failures(result, fail_on_missing)
    text = (
        f"{compared} cell(s) compared: {c['regressed']} regressed, {c['improved']} improved, "
        f"{c['no evidence']} no evidence; {c['only in baseline']} only in baseline, {c['only in new']} only in new "
        f"(threshold {result['threshold_points']:g} points, alpha {result['alpha']:g}): "
    )
    return text + ("FAIL" if failing else "PASS")


def _extra_lines(result: dict, fail_on_missing: bool) -> list[str]:
    lines = [f"fails the gate: {reason}" for reason in failures(result, fail_on_missing)]
    if result["underpowered"]:
        lines.append(
            f"note: {result['underpowered']} cell(s) have too few episodes to reach p < {result['alpha']:g} "
            "(a paired test needs 2 / 2^pairs < alpha): their verdict can only be 'no evidence'"
        )
    lines += [f"note: {n}" for n in result["notes"]]
    return lines


def format_text(result: dict, fail_on_missing: bool = False) -> str:
    rows = table_rows(result)
    numeric = {4, 5, 6, 8}
    widths = [max(len(COLUMNS[i]), *(len(row[i]) for row in rows)) for i in range(len(COLUMNS))]

    def line(values):
        return "  ".join(
            f"{v:>{widths[i]}}" if i in numeric else f"{v:<{widths[i]}}" for i, v in enumerate(values)
        ).rstrip()

    head = [
        f"new: {result['new']}",
        f"baseline: {result['baseline']}",
        UNITS_LINE,
        "",
    ]
    body = [line(COLUMNS), line(["-" * w for w in widths])] + [line(row) for row in rows]
    return "\n".join(head + body + ["", summary_line(result, fail_on_missing)] + _extra_lines(result, fail_on_missing))


def format_markdown(result: dict, fail_on_missing: bool = False) -> str:
    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    lines = [
        "### evla-bench compare",
        "",
        f"new: `{result['new']}`, baseline: `{result['baseline']}`. {UNITS_LINE}",
        "",
        "| " + " | ".join(COLUMNS) + " |",
        "|" + "|".join("---:" if i in (4, 5, 6, 8) else "---" for i in range(len(COLUMNS))) + "|",
    ]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in table_rows(result)]
    lines += ["", f"**{summary_line(result, fail_on_missing)}**"]
    extra = _extra_lines(result, fail_on_missing)
    lines += ["", *(f"- {line.removeprefix('note: ')}" for line in extra)] if extra else []
    return "\n".join(lines) + "\n"
