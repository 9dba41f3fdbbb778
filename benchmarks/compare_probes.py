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
    # the same episodes under another sensor setting, paired across illuminances:
    python benchmarks/compare_probes.py benchmarks/results/competence/adapter_200lux_200lux_aps_as_20lux \
        adapter_200lux benchmarks/results/ood adapter_200lux --match-lux 200=20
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


def renamed(records: list[dict], like: list[dict], match_lux: dict[float, float] | None = None) -> list[dict]:
    """``records`` as cells of ``like``'s policy, each condition labelled as ``like``'s of the
    same lux and exposure, or of the lux ``match_lux`` maps it to (``{200: 20}``: the new run's
    200-lux episodes against the baseline's 20-lux ones); episodes at other levels are left out
    when ``match_lux`` is given."""
    policy = like[0]["job"]["policy"]
    labels = {_light(r["job"]): r["job"]["condition"]["label"] for r in like}
    out = []
    for r in records:
        r = copy.deepcopy(r)
        lux, exposure = _light(r["job"])
        if match_lux is not None:
            if lux not in match_lux:
                continue
            lux = match_lux[lux]
            r["job"]["condition"] = {**r["job"]["condition"], "lux": lux}
        r["job"]["policy"] = policy
        r["job"]["condition"]["label"] = labels.get((lux, exposure), r["job"]["condition"]["label"])
        out.append(r)
    return out


def lux_pairs(items: list[str] | None) -> dict[float, float] | None:
    """``--match-lux 200=20`` items as {new lux: baseline lux}; SystemExit naming a bad item."""
    if not items:
        return None
    pairs = {}
    for item in items:
        new, sep, base = item.partition("=")
        try:
            pairs[float(new)] = float(base)
        except ValueError:
            raise SystemExit(f"--match-lux {item!r}: give NEW_LUX=BASELINE_LUX, e.g. 200=20") from None
        if not sep:
            raise SystemExit(f"--match-lux {item!r}: give NEW_LUX=BASELINE_LUX, e.g. 200=20")
    return pairs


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
    p.add_argument(
        "--match-lux",
        nargs="+",
        metavar="NEW=BASE",
        help="pair the new run's episodes at NEW lux with the baseline's at BASE lux (e.g. 200=20)",
    )
    args = p.parse_args()
    base = records_of(args.baseline_folder, args.baseline_policy)
    if not base:
        raise SystemExit(f"{args.baseline_folder} holds no episode of {args.baseline_policy!r}")
    new = renamed(records_of(args.new_folder, args.new_policy), like=base, match_lux=lux_pairs(args.match_lux))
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
