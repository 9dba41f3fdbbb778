"""Paired comparison of two policies' episodes from any two ``evla-bench run`` folders, matched
on (task, condition, configuration, seed): successes of each, the mean difference in partial
credit (points, 0-100), its exact sign-flip p (``evla_sim.bench.sweeps.stats.sign_flip_test``)
and a Wilson 95 % interval for each success rate. ``evla-bench compare`` matches a policy with
itself across runs; this compares two differently named policies (a probe against its baseline).

    python benchmarks/compare_probes.py \\
        benchmarks/results/competence/image_only_200lux_dart_200lux image_only_200lux_dart \\
        benchmarks/results/policy_probes/image_only_200lux_shift image_only_200lux
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from evla_sim.bench.sweeps.stats import sign_flip_test, wilson_interval


def episodes(folder: Path, policy: str) -> dict[tuple, dict]:
    """The finished episodes of ``policy`` in a run folder's results.jsonl, by (task, condition
    label's lux, configuration, seed); the last record of a key wins (a resumed run)."""
    out = {}
    for line in (folder / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        job = r["job"]
        if job["policy"] != policy or r.get("status") != "ok":
            continue
        out[(job["task"], float(job["condition"]["lux"]), job["config"], job["seed"])] = r
    return out


def compare(new: dict, base: dict) -> list[dict]:
    """One row per (task, lux) cell both runs scored, on their matched episodes."""
    rows = []
    for cell in sorted({k[:2] for k in new} & {k[:2] for k in base}):
        keys = sorted(k for k in new if k[:2] == cell and k in base)
        a = np.array([100.0 * new[k]["score"] for k in keys])
        b = np.array([100.0 * base[k]["score"] for k in keys])
        wins_a = sum(bool(new[k]["is_success"]) for k in keys)
        wins_b = sum(bool(base[k]["is_success"]) for k in keys)
        p, method = sign_flip_test(a - b)
        rows.append(
            {
                "task": cell[0],
                "lux": cell[1],
                "episodes": len(keys),
                "new_successes": wins_a,
                "baseline_successes": wins_b,
                "new_interval": wilson_interval(wins_a, len(keys)),
                "baseline_interval": wilson_interval(wins_b, len(keys)),
                "difference_points": float(np.mean(a - b)) if keys else 0.0,
                "p": p,
                "test": method,
            }
        )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("new_folder", type=Path)
    p.add_argument("new_policy")
    p.add_argument("baseline_folder", type=Path)
    p.add_argument("baseline_policy")
    p.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = p.parse_args()
    rows = compare(episodes(args.new_folder, args.new_policy), episodes(args.baseline_folder, args.baseline_policy))
    print(f"| cell | {args.new_policy} | {args.baseline_policy} | difference (points) | p |")
    print("|---|---|---|---|---|")
    for r in rows:
        lo_a, hi_a = r["new_interval"]
        lo_b, hi_b = r["baseline_interval"]
        print(
            f"| {r['lux']:g} lux | {r['new_successes']}/{r['episodes']} ({lo_a:.0%}-{hi_a:.0%}) "
            f"| {r['baseline_successes']}/{r['episodes']} ({lo_b:.0%}-{hi_b:.0%}) "
            f"| {r['difference_points']:+.1f} | {r['p']:.3g} |"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
