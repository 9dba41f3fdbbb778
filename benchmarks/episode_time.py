"""Where a sweep episode's time goes: one learned policy's episodes run as a sweep worker runs
them (:func:`evla_sim.bench.sweeps.sweep.run_job`: a new env and policy per episode, the policy
on one torch thread), with timers around each part.

Parts, seconds per episode: ``setup`` (the recipe loaded, ``gym.make``, the policy made), the
env's ``reset``, ``env.step`` as a whole and within it ``render`` (the wrist camera's renders, main
thread) and ``sensor`` (the DAVIS346's feeds, in the env's helper thread, overlapping the next
render: the time ``env.step`` spends waiting for it is inside ``env.step`` less ``render``), the
``policy`` (its calls: a chunk's inference when it re-plans, a queue pop otherwise) and the
``rollout`` rest (event frame, bookkeeping). Instance attributes are wrapped, nothing else
changes; the timers cost about a microsecond a call.

    python benchmarks/episode_time.py --policy adapter --lux 20 --configs 0 1 2 3 4 --json FILE
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


class _Timer:
    """Seconds and calls accumulated by wrapped callables."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, name: str, function):
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start
                self.calls[name] = self.calls.get(name, 0) + 1

        return timed


class _TimedPolicy:
    """``policy`` with its calls timed; every other attribute is the policy's own."""

    def __init__(self, policy, timer: _Timer):
        self._policy = policy
        self._call = timer.wrap("policy", policy.__call__)

    def __call__(self, observation):
        return self._call(observation)

    def __getattr__(self, name):
        return getattr(self._policy, name)


def episode_parts(policy_name: str, lux: float, config: int, seed: int, max_steps: int, task: str) -> dict:
    """One episode timed by part (see the module docstring)."""
    import gymnasium as gym
    import torch

    import evla_sim  # noqa: F401  (registers EVLA/*)
    from evla_sim.bench.sweeps.sweep import POLICY_THREADS
    from evla_sim.policies import load_recipe, make_policy
    from evla_sim.rollout import run_episode

    timer = _Timer()
    start = time.perf_counter()
    recipe = load_recipe(policy_name)
    env = gym.make(task, lux=lux, max_episode_steps=max_steps)
    policy = make_policy(recipe, env)
    torch.set_num_threads(POLICY_THREADS)
    setup_s = time.perf_counter() - start
    try:
        inner = env.unwrapped
        env.reset(seed=seed, options={"config": config})  # makes the sensor, so that its feed can be wrapped
        inner.camera.render_uint8 = timer.wrap("render", inner.camera.render_uint8)
        inner.sensor.feed = timer.wrap("sensor", inner.sensor.feed)
        env.reset = timer.wrap("reset", env.reset)
        env.step = timer.wrap("env.step", env.step)
        start = time.perf_counter()
        outcome = run_episode(env, _TimedPolicy(policy, timer), seed=seed, options={"config": config})
        wall_s = time.perf_counter() - start
    finally:
        env.close()
    s = timer.seconds
    return {
        "config": config,
        "seed": seed,
        "steps": outcome.steps,
        "is_success": outcome.is_success,
        "setup_s": setup_s,
        "episode_s": wall_s,
        "reset_s": s.get("reset", 0.0),
        "env_step_s": s.get("env.step", 0.0),
        "render_s": s.get("render", 0.0),
        "renders": timer.calls.get("render", 0),
        "sensor_s": s.get("sensor", 0.0),
        "policy_s": s.get("policy", 0.0),
        "rollout_rest_s": wall_s - s.get("reset", 0.0) - s.get("env.step", 0.0) - s.get("policy", 0.0),
    }


def summarise(episodes: list[dict]) -> dict:
    """Totals over the episodes, each part's share of setup + episode time, and episodes an
    hour per process at the measured pace."""
    keys = ("setup_s", "reset_s", "env_step_s", "render_s", "sensor_s", "policy_s", "rollout_rest_s")
    total = {k: sum(e[k] for e in episodes) for k in keys}
    wall = total["setup_s"] + sum(e["episode_s"] for e in episodes)
    steps = sum(e["steps"] for e in episodes)
    return {
        "episodes": len(episodes),
        "steps": steps,
        "wall_s": wall,
        "share_of_wall": {k: round(v / wall, 3) for k, v in total.items()},
        "ms_per_step": {
            k: round(1e3 * total[k] / steps, 2) for k in ("env_step_s", "render_s", "sensor_s", "policy_s")
        },
        "renders_per_step": round(sum(e["renders"] for e in episodes) / steps, 2),
        "episodes_per_hour_one_process": round(3600 * len(episodes) / wall, 1),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default="adapter")
    parser.add_argument("--task", default="EVLA/PickPlace-v0")
    parser.add_argument("--lux", type=float, default=20.0)
    parser.add_argument("--configs", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-episode-steps", type=int, default=600)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    from evla_sim.provenance import run_context

    episodes = []
    for config in args.configs:
        episodes.append(episode_parts(args.policy, args.lux, config, args.seed, args.max_episode_steps, args.task))
        e = episodes[-1]
        print(
            f"config {config}: {e['steps']} steps, success {e['is_success']}, setup {e['setup_s']:.2f} s, "
            f"episode {e['episode_s']:.2f} s (env.step {e['env_step_s']:.2f}, render {e['render_s']:.2f}, "
            f"sensor {e['sensor_s']:.2f}, policy {e['policy_s']:.2f})"
        )
    summary = summarise(episodes)
    print(json.dumps(summary, indent=1))
    if args.json:
        record = {"command": "python benchmarks/episode_time.py", "args": vars(args) | {"json": None}}
        record |= {"context": run_context(), "summary": summary, "episodes": episodes}
        args.json.write_text(json.dumps(record, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
