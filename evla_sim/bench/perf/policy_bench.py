"""Inference time of the learned policy recipes: milliseconds per predicted action chunk.

A chunk is what a synchronous chunked policy computes when its action queue is empty (paper
"E-VLA: Event-Augmented Vision-Language-Action Model for Dark and Blurred Scenes", Sec. 3.2:
a new chunk only once the last one has been executed): building the model input from the
observation (resizing, the event frame or the overlay of the window's raw events), the
pre-processor, the forward pass and the post-processor. Budget: one control period at 30 Hz,
33 ms, on one core, so that even a policy that re-planned every step would keep up.

Method: the scripted expert drives EVLA/PickPlace-v0 (fixed configuration 0, 200 lux) so that
the observations and event streams are those of a real episode; at each of ``steps`` control
steps the learned policy's queue is emptied and the policy is called on that step's
observation, timed with ``time.perf_counter`` under ``torch.set_num_threads(threads)``. The
first ``warmup`` calls are not counted. Reported per recipe: median and 90th percentile
milliseconds, and the parameter count.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

TARGET_MS_PER_CHUNK = 1000.0 / 30.0
"""One control period at 30 Hz."""


@dataclass(frozen=True)
class PolicyBenchConfig:
    env_id: str = "EVLA/PickPlace-v0"
    lux: float = 200.0
    steps: int = 60
    warmup: int = 5
    threads: int = 1

    def __post_init__(self):
        if self.steps <= self.warmup or self.warmup < 0:
            raise ValueError(f"steps ({self.steps!r}) must exceed warmup ({self.warmup!r}) >= 0")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1; got {self.threads!r}")


def learned_recipes() -> list[str]:
    """Names of the recipes in ``policies/`` that name a checkpoint (the learned ones)."""
    from evla_sim.policies.recipes import available_recipes, load_recipe

    return [name for name in available_recipes() if load_recipe(name).checkpoint is not None]


def time_recipe(name: str, cfg: PolicyBenchConfig = PolicyBenchConfig()) -> dict:
    """Milliseconds per chunk of recipe ``name`` (module docstring)."""
    import gymnasium as gym
    import torch

    import evla_sim  # noqa: F401  (registers EVLA/*)
    from evla_sim.experts import for_env
    from evla_sim.policies.recipes import load_recipe, make_policy
    from evla_sim.rollout import EventWindowView, frame_builder, policy_input

    recipe = load_recipe(name)
    previous = torch.get_num_threads()
    torch.set_num_threads(cfg.threads)
    env = gym.make(cfg.env_id, lux=cfg.lux)
    try:
        policy = make_policy(recipe, env)
        if not hasattr(policy, "replan"):
            raise ValueError(f"policy recipe {name!r}: its policy has no replan() (an EvlaRolloutPolicy has)")
        expert = for_env(env)
        builder = frame_builder(env, policy.event_frame)
        obs, info = env.reset(seed=0, options={"config": 0})
        expert.reset()
        policy.reset()
        times = []
        for step in range(cfg.steps):
            if builder is not None:
                builder.append(obs["events"])
            window = None if builder is None else EventWindowView(builder, int(info["t_us"]))
            view = policy_input(obs, env.unwrapped.task, None if window is None else window.frame(), window)
            policy.replan()  # an empty queue: this call predicts a chunk
            t0 = time.perf_counter()
            policy(view)
            if step >= cfg.warmup:
                times.append(time.perf_counter() - t0)
            obs, _, terminated, truncated, info = env.step(expert(view))
            if terminated or truncated:
                break
        parameters, fusion = policy.parameter_count, policy.fusion
    finally:
        env.close()
        torch.set_num_threads(previous)
    ms = np.asarray(times) * 1e3
    return {
        "recipe": name,
        "fusion": fusion,
        "parameters": int(parameters),
        "threads": cfg.threads,
        "chunks": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "target_ms": TARGET_MS_PER_CHUNK,
    }


def run(names: list[str] | None = None, cfg: PolicyBenchConfig = PolicyBenchConfig()) -> list[dict]:
    """:func:`time_recipe` for each of ``names`` (default: :func:`learned_recipes`)."""
    return [time_recipe(name, cfg) for name in (learned_recipes() if names is None else names)]
