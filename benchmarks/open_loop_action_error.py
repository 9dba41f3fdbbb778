"""What each learned policy would do, step by step, along the scripted expert's own Pick-Place
episodes, per lux: the open-loop action error that separates perception from closed-loop drift.

    python benchmarks/open_loop_action_error.py --json benchmarks/results/open_loop_action_error.json

The expert (privileged state, reads no camera) drives every episode, so all policies see the same
observations: the camera frames, events and joint state of a trajectory that succeeds. At each
control step every policy predicts a fresh chunk from that observation (``n_action_steps=1``, so
it re-plans each step) and its first action is compared with the expert's, the action it was
trained to imitate. A policy whose closed-loop success falls with the light while its open-loop
error does not is failing by drift (small errors compounding into states the demonstrations never
show); one whose open-loop error rises with the success drop cannot see the scene any more.

``--black-image`` zeroes the APS frame the learned policies see (the expert is unaffected): at
200 lux it asks what the event path alone carries, the limit of a policy whose frames are black.

Errors are mean absolute differences in LeRobot's SO100 units: degrees for the five arm joints
(their mean), 0-100 for the gripper; reported over the whole episode and for the reach phase
(before the env's ``picked`` stage first holds), where a policy must find the cube by sight.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.policies.recipes import load_recipe, make_policy
from evla_sim.provenance import run_context
from evla_sim.rollout import EventWindowView, RolloutObserver, frame_builder, policy_input, run_episode

DEFAULT_POLICIES = ("image_only", "image_augment", "image_enhance", "overlay", "adapter")
DEFAULT_LUX = (200, 75, 40, 30, 25, 20, 10)


class ActionErrorProbe(RolloutObserver):
    """Calls each learned policy on every observation of the expert's episode and keeps the
    absolute error of its first action against the expert's, per step."""

    def __init__(self, env, policies: dict, black_image: bool):
        self.policies = policies
        self.builders = {name: frame_builder(env, p.event_frame) for name, p in policies.items()}
        self.black_image = black_image
        self.errors = {name: [] for name in policies}
        self.picked: list[bool] = []

    def on_reset(self, step) -> None:
        for name, policy in self.policies.items():
            policy.reset()
            self.errors[name].clear()
            if self.builders[name] is not None:
                self.builders[name].reset()
                self.builders[name].append(step.obs["events"])
        self.picked.clear()
        self._t_us = step.info["t_us"]

    def on_action(self, step, action) -> None:
        obs = step.obs
        if self.black_image:
            obs = dict(obs, image=np.zeros_like(obs["image"]))
        self.picked.append(bool(step.info["stages"].get("picked", False)))
        for name, policy in self.policies.items():
            builder = self.builders[name]
            window = None if builder is None else EventWindowView(builder, int(self._t_us))
            predicted = policy(policy_input(obs, step.task, None if window is None else window.frame(), window))
            self.errors[name].append(np.abs(np.asarray(predicted, np.float64) - np.asarray(action, np.float64)))

    def on_step(self, step) -> None:
        self._t_us = step.info["t_us"]
        for builder in self.builders.values():
            if builder is not None:
                builder.append(step.obs["events"])


def summarise(errors: list[np.ndarray], picked: list[bool]) -> dict:
    e = np.asarray(errors)  # (steps, 6)
    reach = ~np.maximum.accumulate(np.asarray(picked, bool))
    out = {"arm_deg": float(e[:, :5].mean()), "gripper": float(e[:, 5].mean()), "steps": len(e)}
    out["reach_arm_deg"] = float(e[reach, :5].mean()) if reach.any() else None
    return out


def plot(runs: list[dict], path: str) -> None:
    """One panel per run (``--json`` output): each policy's mean arm-joint error per lux level,
    whole episode (solid) and reach phase (dashed), brightest on the left; a policy keeps its
    colour across panels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(n for run in runs for r in run["rows"] for n in r["policies"]))
    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 4), squeeze=False, sharey=True)
    for ax, run in zip(axes[0], runs):
        x = np.arange(len(run["rows"]))
        for name in run["rows"][0]["policies"]:
            colour = f"C{names.index(name)}"
            ax.plot(x, [r["policies"][name]["arm_deg"] for r in run["rows"]], "o-", color=colour, label=name)
            reach = [r["policies"][name]["reach_arm_deg"] for r in run["rows"]]
            ax.plot(x, [np.nan if v is None else v for v in reach], "--", color=colour, alpha=0.6)
        ax.set_xticks(x, [f"{r['lux']:g}" for r in run["rows"]])
        ax.set_xlabel("illuminance (lux)")
        ax.set_title("APS frame zeroed" if run["black_image"] else "as the sensor sees it")
        ax.grid(alpha=0.3)
        ax.legend(title="solid: episode, dashed: reach", fontsize=8)
    axes[0][0].set_ylabel("mean |action - expert| of the arm joints (deg)")
    fig.suptitle(f"open-loop action error along the expert's Pick-Place episodes (configurations {runs[0]['configs']})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policies", nargs="+", default=list(DEFAULT_POLICIES), help="recipe names")
    parser.add_argument("--lux", type=float, nargs="+", default=list(DEFAULT_LUX))
    parser.add_argument("--configs", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--black-image", action="store_true", help="zero the APS frame the learned policies see")
    parser.add_argument("--json", default=None)
    parser.add_argument(
        "--png", default=None, help="plot the results (with --from-json: of those files, running nothing)"
    )
    parser.add_argument("--from-json", nargs="+", default=None, metavar="JSON", help="earlier --json outputs to plot")
    args = parser.parse_args()
    if args.from_json:
        if not args.png:
            raise SystemExit("--from-json only plots: give --png PATH")
        plot([json.loads(Path(p).read_text()) for p in args.from_json], args.png)
        print(f"wrote {args.png}")
        return

    rows = []
    for lux in args.lux:
        env = gym.make("EVLA/PickPlace-v0", lux=lux, max_episode_steps=600)
        expert = make_policy(load_recipe("scripted_expert"), env)
        policies = {}
        for name in args.policies:
            recipe = load_recipe(name)
            if recipe.kind == "scripted":
                raise SystemExit(f"--policies: {name!r} is the scripted expert, which drives the episodes")
            policies[name] = make_policy(
                dataclasses.replace(recipe, options={**recipe.options, "n_action_steps": 1}), env
            )
        probe = ActionErrorProbe(env, policies, args.black_image)
        per = {name: [] for name in policies}
        start = time.perf_counter()
        for config in args.configs:
            outcome = run_episode(env, expert, seed=0, options={"config": config}, observers=[probe])
            if not outcome.is_success:
                print(f"  warning: the expert failed configuration {config} at {lux:g} lux", flush=True)
            for name in policies:
                per[name].append(summarise(probe.errors[name], probe.picked))
        env.close()
        row = {"lux": lux, "black_image": args.black_image, "policies": {}}
        for name, episodes in per.items():
            reach = [e["reach_arm_deg"] for e in episodes if e["reach_arm_deg"] is not None]
            row["policies"][name] = {
                "arm_deg": float(np.mean([e["arm_deg"] for e in episodes])),
                "reach_arm_deg": float(np.mean(reach)) if reach else None,
                "gripper": float(np.mean([e["gripper"] for e in episodes])),
                "episodes": episodes,
            }
        rows.append(row)
        cells = "  ".join(
            f"{n} {v['arm_deg']:5.2f}/{v['reach_arm_deg']:5.2f}/{v['gripper']:5.1f}" for n, v in row["policies"].items()
        )
        print(f"{lux:>6g} lux ({time.perf_counter() - start:4.0f} s)  arm/reach deg, gripper:  {cells}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "benchmark": "open_loop_action_error",
                    "configs": args.configs,
                    "black_image": args.black_image,
                    "rows": rows,
                    "context": run_context(),
                },
                f,
                indent=1,
            )
        print(f"wrote {args.json}")
    if args.png:
        plot([{"configs": args.configs, "black_image": args.black_image, "rows": rows}], args.png)
        print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
