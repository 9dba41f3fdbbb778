"""Write the re-planning probe recipes of committed learned policies: one recipe per execution
horizon (a new chunk every 1, 5, 10, 20 or 40 control steps, recipe option ``n_action_steps``) and
one with ACT's temporal ensembling (a chunk every step, ``temporal_ensemble_coeff`` 0.01, ACT's
default), each reading the policy's own checkpoint and event frame.

    python benchmarks/make_replan_recipes.py image_only_200lux
    evla-bench run --preset competence --lux 200 --configs all --seeds 0 1 --max-episode-steps 600 \\
        --policy benchmarks/probe_recipes/image_only_200lux_replan*.json \\
        benchmarks/probe_recipes/image_only_200lux_ensemble.json \\
        --out benchmarks/results/policy_probes/replan_image_only_200lux

The recipes go to ``benchmarks/probe_recipes/`` (their checkpoint path is relative to it).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from evla_sim.policies.recipes import load_recipe

HORIZONS = (1, 5, 10, 20, 40)
ENSEMBLE_COEFF = 0.01
"""ACT's default (Zhao et al., RSS 2023; LeRobot's ``ACTConfig.temporal_ensemble_coeff`` docs)."""
OUT = Path(__file__).resolve().parent / "probe_recipes"


def probe_recipes(name: str) -> dict[str, dict]:
    """The probe recipes of the committed recipe ``name``, by file stem."""
    recipe = load_recipe(name)
    if recipe.checkpoint is None:
        raise SystemExit(f"recipe {name!r} has no checkpoint: nothing to probe")
    base = {
        "kind": "entry_point",
        "event_frame": None if recipe.event_frame is None else recipe.event_frame.to_dict(),
        "checkpoint": os.path.relpath(recipe.checkpoint, OUT),
        "entry_point": recipe.entry_point,
    }
    out = {}
    for n in HORIZONS:
        stem = f"{name}_replan{n}"
        out[stem] = {
            "name": stem,
            "description": f"{name}, a new chunk every {n} control steps (diagnostic)",
            **base,
            "options": {"n_action_steps": n},
        }
    stem = f"{name}_ensemble"
    out[stem] = {
        "name": stem,
        "description": f"{name}, a chunk every step, ACT temporal ensembling (coefficient {ENSEMBLE_COEFF})",
        **base,
        "options": {"n_action_steps": 1, "temporal_ensemble_coeff": ENSEMBLE_COEFF},
    }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", help="committed recipe names, e.g. image_only_200lux")
    args = parser.parse_args()
    OUT.mkdir(exist_ok=True)
    for name in args.policies:
        for stem, recipe in probe_recipes(name).items():
            path = OUT / f"{stem}.json"
            path.write_text(json.dumps(recipe, indent=2) + "\n")
            print(path)


if __name__ == "__main__":
    main()
