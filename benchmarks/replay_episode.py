"""Re-run one committed episode of a sweep and check that it reproduces exactly.

    python benchmarks/replay_episode.py benchmarks/results/lowlight/results.jsonl \
        "EVLA/PickPlace-v0|75 lux|scripted_expert||config=0|seed=0"

Reads the row's job (task, condition, policy recipe, event-frame variant, configuration, seed,
env arguments), checks that the recipe is the one the row was made with (its SHA-256), runs the
episode again with ``evla-bench run``'s own episode runner, and compares
steps, score, success and the DVS event count. Exit 0 when all four match, 1 (printing both
values) when one differs, 2 on bad input.

Exact reproduction holds for the same pinned packages (``constraints.txt``) and, for a learned
policy, the same torch CPU kernel level (``torch.backends.cpu.get_cpu_capability()``): torch's
kernels round differently per instruction set and the closed loop amplifies the difference.
``--torch-capability LEVEL`` names the level the row was made under; on another level the
replay still runs and prints its values, and exits 0 with the reason instead of failing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

FIELDS = ("steps", "score", "is_success", "events")


def find_row(path: Path, key: str) -> dict:
    for line in path.read_text().splitlines():
        if line.strip():
            row = json.loads(line)
            if row.get("key") == key:
                return row
    raise ValueError(f"{path} has no row with key {key!r}")


def replay(row: dict) -> dict:
    """The row's episode run again by the sweep's own episode runner
    (:func:`evla_sim.bench.sweeps.sweep.run_job`): its :data:`FIELDS`."""
    from evla_sim.bench.sweeps.presets import Condition, Variant
    from evla_sim.bench.sweeps.sweep import Job, run_job
    from evla_sim.policies import load_recipe

    j = row["job"]
    sha = load_recipe(j["policy"]).sha256
    if sha != row["recipe_sha256"]:
        raise ValueError(
            f"recipe {j['policy']!r} has changed since the row was made (SHA-256 {sha[:12]} "
            f"against the row's {row['recipe_sha256'][:12]}): the episode cannot reproduce"
        )
    job = Job(
        j["task"],
        Condition(**j["condition"]),
        j["policy"],
        Variant(**j["variant"]),
        j["config"],
        j["seed"],
        j["env_kwargs"],
    )
    return {f: run_job(job)[f] for f in FIELDS}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("results", type=Path, help="a sweep's results.jsonl")
    p.add_argument("key", help="the row's key (its 'key' field)")
    p.add_argument("--torch-capability", default=None, help="the torch CPU kernel level the row was made under")
    args = p.parse_args(argv)
    try:
        row = find_row(args.results, args.key)
        now = replay(row)
    except (OSError, ValueError, KeyError) as err:
        print(f"replay_episode: error: {err}", file=sys.stderr)
        return 2
    from evla_sim.provenance import torch_cpu_capability

    then = {f: row[f] for f in FIELDS}
    print(f"{args.key}\n  committed: {then}\n  now:       {now}")
    if now == then:
        print("  reproduced exactly")
        return 0
    level = torch_cpu_capability()
    if args.torch_capability is not None and level != args.torch_capability:
        print(f"  differs, as it may: made under torch CPU capability {args.torch_capability}, replayed under {level}")
        return 0
    print("  DIFFERS under the same packages and kernel level", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
