"""Train a probe of the study's image-only policy and adapter on other data: image only (4000
steps), then the adapter's Event and Joint stages from it (1500 steps each), with the study's
configs (``evla_sim.bench.paper.study``: the CNN with the 4-px shift, 20 of 40 actions executed,
the progressive schedule) but its earlier adapter recipe, which the probes below were made with;
``--adapter-steps 4500`` and ``--adapter-config`` with the fields of ``study.ADAPTER_GATE`` give
the study's current one. Each stage exports to ``runs/exp/policies/checkpoints/``
and writes its recipe to ``runs/exp/policies/`` (score it with
``EVLA_POLICY_PATH=runs/exp/policies evla-bench run --policy NAME ...``). A stage whose export
exists is skipped, so a killed chain resumes where it stopped.

    python benchmarks/train_probe_chain.py --suffix 200lux_dart --dataset data/pickplace-200lux-dart
    python benchmarks/train_probe_chain.py --suffix 200lux_dart --dataset data/... --only image
    python benchmarks/train_probe_chain.py --suffix 200lux --dataset data/... --only events
    python benchmarks/train_probe_chain.py --suffix mix_dark_events --dataset data/pickplace-200lux \
        data/pickplace-100-40lux --only adapter --image-init policies/checkpoints/image_only \
        --adapter-config '{"dark_events": true}'

Policies: ``image_only_<suffix>``, ``adapter_<suffix>_events``, ``adapter_<suffix>``; with
``--only events`` instead ``events_only_<suffix>`` (the event frame alone through the same CNN,
4000 steps from random weights, as image only: what the events carry without the APS frame);
with ``--only overlay`` ``overlay_<suffix>``, the study's overlay with the fields
``--overlay-config`` adds.
``--image-init`` starts the Event stage from an exported image-only policy instead of the chain's
own (e.g. the study's committed one), ``--adapter-config`` adds config fields to both adapter
stages (the one change a probe tests), ``--adapter-steps`` sets their length (default 1500).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from evla_sim.bench.paper.study import CNN, EVENT_STAGE, JOINT_STAGE, REPLAN

ROOT = Path(__file__).resolve().parent.parent
EXP = ROOT / "runs" / "exp"
RECIPES = EXP / "policies"
ENTRY_POINT = "evla_sim.policies.evla.rollout_policy:make_evla_policy"
PROBE_STAGE_STEPS = 1500
"""The adapter stages' default length: the study's earlier 1500 steps, which the probes'
documented commands assume (the study now trains 4500, ``study.STAGE_STEPS``)."""


def stages(
    suffix: str,
    image_init: str | None = None,
    adapter_config: dict | None = None,
    adapter_steps: int = PROBE_STAGE_STEPS,
) -> list[dict]:
    """The chain's stages: name, fusion, steps, config, the stage it starts from (a stage name,
    or ``image_init``, an exported policy's folder, for the Event stage); each adapter stage
    trains ``adapter_steps`` steps."""
    image, events, joint = f"image_only_{suffix}", f"adapter_{suffix}_events", f"adapter_{suffix}"
    extra = adapter_config or {}
    return [
        {"name": image, "fusion": "image", "steps": 4000, "config": {**REPLAN, **CNN}, "init": None},
        {
            "name": events,
            "fusion": "adapter",
            "steps": adapter_steps,
            "config": {**REPLAN, **CNN, **EVENT_STAGE, **extra},
            "init": image_init or image,
        },
        {
            "name": joint,
            "fusion": "adapter",
            "steps": adapter_steps,
            "config": {**REPLAN, **CNN, **JOINT_STAGE, **extra},
            "init": events,
        },
    ]


def events_only(suffix: str) -> dict:
    """The events-only diagnostic: image only's recipe with the event frame as its one image."""
    return {
        "name": f"events_only_{suffix}",
        "fusion": "events",
        "steps": 4000,
        "config": {**REPLAN, **CNN},
        "init": None,
    }


def overlay(suffix: str, config: dict | None = None) -> dict:
    """The study's overlay (the ViT, 20 of 40 actions executed, 4000 steps from random weights)
    with the fields ``config`` adds."""
    return {
        "name": f"overlay_{suffix}",
        "fusion": "overlay",
        "steps": 4000,
        "config": {**REPLAN, **(config or {})},
        "init": None,
    }


def train(stage: dict, datasets: list[str], threads: int | None) -> None:
    export = RECIPES / "checkpoints" / stage["name"]
    if (export / "training.json").exists():
        print(f"{stage['name']}: exported already, skipped", flush=True)
        return
    run = EXP / stage["name"]
    run.mkdir(parents=True, exist_ok=True)
    config = run / "config.json"
    if not config.exists():
        config.write_text(json.dumps(stage["config"]))
    argv = [sys.executable, "-m", "evla_sim.train.cli", "--dataset", *datasets, "--out", str(run)]
    argv += ["--steps", str(stage["steps"]), "--batch-size", "32", "--checkpoint-every", "500", "--no-progress"]
    argv += ["--cache-dir", str(ROOT / "runs" / "cache"), "--export", str(export)]
    if threads:
        argv += ["--threads", str(threads)]
    if any(run.glob("checkpoints/[0-9]*/training_state.pt")):
        argv.append("--resume")  # the run's own config, seed and starting weights
    else:
        argv += ["--fusion", stage["fusion"], "--seed", "0", "--config-json", str(config)]
        if stage["init"]:
            named = RECIPES / "checkpoints" / stage["init"]
            argv += ["--init-from", str(named if named.exists() else Path(stage["init"]).resolve())]
    print(" ".join(argv), flush=True)
    subprocess.run(argv, check=True)
    training = json.loads((export / "training.json").read_text())
    recipe = {
        "name": stage["name"],
        "kind": "entry_point",
        "description": f"probe: {stage['fusion']} on {', '.join(datasets)}, {stage['steps']} steps "
        f"(benchmarks/train_probe_chain.py)",
        "event_frame": training["config"].get("event_frame") if stage["fusion"] != "image" else None,
        "checkpoint": f"checkpoints/{stage['name']}",
        "entry_point": ENTRY_POINT,
        "options": {"n_action_steps": REPLAN["n_action_steps"]},
    }
    (RECIPES / f"{stage['name']}.json").write_text(json.dumps(recipe, indent=2) + "\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suffix", required=True, help="the policies' names end in it")
    p.add_argument("--dataset", nargs="+", required=True, help="evla-record dataset folders")
    p.add_argument(
        "--only",
        choices=("image", "adapter", "events", "overlay"),
        default=None,
        help="image only, the adapter stages, the events-only diagnostic or the overlay",
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads per training")
    p.add_argument("--image-init", default=None, help="an exported image-only policy the Event stage starts from")
    p.add_argument("--adapter-config", type=json.loads, default=None, help="JSON config fields for the adapter stages")
    p.add_argument("--overlay-config", type=json.loads, default=None, help="JSON config fields for the overlay")
    p.add_argument(
        "--adapter-steps",
        type=int,
        default=PROBE_STAGE_STEPS,
        help=f"steps per adapter stage (default {PROBE_STAGE_STEPS})",
    )
    args = p.parse_args()
    if args.adapter_steps < 1:
        p.error(f"--adapter-steps must be a positive integer; got {args.adapter_steps}")
    chain = stages(args.suffix, args.image_init, args.adapter_config, args.adapter_steps)
    chain = chain[:1] if args.only == "image" else chain[1:] if args.only == "adapter" else chain
    if args.only == "events":
        chain = [events_only(args.suffix)]
    if args.only == "overlay":
        chain = [overlay(args.suffix, args.overlay_config)]
    RECIPES.mkdir(parents=True, exist_ok=True)
    for stage in chain:
        train(stage, args.dataset, args.threads)


if __name__ == "__main__":
    main()
