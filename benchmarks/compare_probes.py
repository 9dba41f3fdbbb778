"""Paired comparison of two differently named policies from any two ``evla-bench run`` folders:
``evla-bench compare`` (:func:`evla_sim.bench.sweeps.compare.compare_records`) matches a policy
with itself across runs; this renames the new policy's cells to the baseline's (its policy, and
each condition to the baseline's label of the same lux and exposure, e.g. ``200 lux`` to ``200 lux
(train)``) and then runs the same comparison (episodes matched on configuration and seed, partial credit in points with
failed episodes as 0, the exact sign-flip test), adding each side's successes with a Wilson 95 %
interval.

    python benchmarks/compare_probes.py \\
        benchmarks/results/competence/image_only_200lux_dart_200lux image_only_200lux_dart \\
        benchmarks/results/ood image_only_200lux
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

from evla_sim.bench.sweeps.compare import compare_key, compare_records, load_records, recipe_name
from evla_sim.bench.sweeps.stats import wilson_interval


def _light(job: dict) -> tuple[float, float]:
    return float(job["condition"]["lux"]), float(job["condition"].get("exposure_s", 0.0))


def records_of(folder: Path, policy: str) -> list[dict]:
    """The records of ``policy`` in a run folder."""
    _, records = load_records(folder)
    return [r for r in records if recipe_name(r["job"]["policy"]) == policy]


def renamed(records: list[dict], like: list[dict]) -> list[dict]:
    """``records`` as cells of ``like``'s policy, each condition labelled as ``like``'s of the
    same lux and exposure."""
    policy = like[0]["job"]["policy"]
    labels = {_light(r["job"]): r["job"]["condition"]["label"] for r in like}
    out = []
    for r in records:
        r = copy.deepcopy(r)
        r["job"]["policy"] = policy
        r["job"]["condition"]["label"] = labels.get(_light(r["job"]), r["job"]["condition"]["label"])
        out.append(r)
    return out


def successes(records: list[dict], cell: tuple) -> tuple[int, int]:
    """(successes, episodes) of one cell (:func:`compare_key`)."""
    mine = [r for r in records if compare_key(r["job"]) == cell]
    return sum(bool(r.get("is_success")) for r in mine), len(mine)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("new_folder", type=Path)
    p.add_argument("new_policy")
    p.add_argument("baseline_folder", type=Path)
    p.add_argument("baseline_policy")
    p.add_argument("--json", type=Path, default=None, help="also write the comparison here")
    args = p.parse_args()
    base = records_of(args.baseline_folder, args.baseline_policy)
    if not base:
        raise SystemExit(f"{args.baseline_folder} holds no episode of {args.baseline_policy!r}")
    new = renamed(records_of(args.new_folder, args.new_policy), like=base)
    result = compare_records(new, base, new_path=args.new_folder, baseline_path=args.baseline_folder)
    print(f"| cell | {args.new_policy} | {args.baseline_policy} | difference (points) | p |")
    print("|---|---|---|---|---|")
    for row in result["cells"]:
        if row["p"] is None:
            continue  # a cell only one side scored
        cell = (row["task"], row["policy"], row["variant"], row["condition"])
        sides = []
        for records in (new, base):
            k, n = successes(records, cell)
            lo, hi = wilson_interval(k, n)
            sides.append(f"{k}/{n} ({lo:.0%}-{hi:.0%})")
        print(f"| {row['condition']} | {sides[0]} | {sides[1]} | {row['difference_points']:+.1f} | {row['p']:.3g} |")
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
