"""``evla-bench expert``: the scripted expert through the full env (camera and sensor on).

Each episode: ``gym.make(env_id, lux=...)``, ``reset(seed, options={"config": i})`` (or a random
spawn for seeded episodes), the expert's actions until success or the time limit. The scores are
the env's partial credit (``info["score"]``); the table has one row per method (here: the
scripted expert) and one column per lux, cells = mean partial credit in % with n and a 95 %
bootstrap interval. Physics does not depend on rendering or lux, so the expert's outcome must be
identical at every lux: a check of the simulator, and a floor for learned policies.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from evla_sim.bench.context import run_context
from evla_sim.bench.stats import bootstrap_mean_interval, wilson_interval


@dataclass(frozen=True)
class ExpertEpisode:
    """One episode to run: env id and kwargs, reset seed and options (all JSON values)."""

    env_id: str
    env_kwargs: dict = field(default_factory=dict)
    seed: int = 0
    options: dict = field(default_factory=dict)


def run_episode(episode: ExpertEpisode) -> dict:
    """Run the scripted expert for one episode; returns its scores and counters."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers the ids in spawned workers)
    from evla_sim.experts import for_env

    start = time.perf_counter()
    env = gym.make(episode.env_id, **episode.env_kwargs)
    expert = for_env(env)
    obs, info = env.reset(seed=episode.seed, options=dict(episode.options))
    expert.reset()
    steps = events = renders = 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, _, terminated, truncated, info = env.step(expert(obs))
        steps += 1
        events += int(obs["events"].size)
        renders += int(info["renders"])
    result = {
        **dataclasses.asdict(episode),
        "score": float(info["score"]),
        "is_success": bool(info["is_success"]),
        "stages": dict(info["stages"]),
        "steps": steps,
        "sim_time_s": steps / 30.0,
        "events": events,
        "renders_per_step": renders / max(steps, 1),
        "cube_episode": env.unwrapped.episode,
        "wall_s": time.perf_counter() - start,
    }
    env.close()
    return result


def run_episodes(episodes: list[ExpertEpisode], workers: int | None = None, progress: bool = True) -> list[dict]:
    """Run episodes on a local process pool (``spawn``: safe with EGL); results in input order."""
    workers = workers or os.cpu_count() or 1
    results: list[dict | None] = [None] * len(episodes)
    bar = tqdm(total=len(episodes), desc="expert episodes", unit="ep", disable=not progress)
    if workers == 1:
        for i, ep in enumerate(episodes):
            results[i] = run_episode(ep)
            bar.update()
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for i, result in pool.imap_unordered(_indexed, list(enumerate(episodes))):
                results[i] = result
                bar.update()
    bar.close()
    return results  # type: ignore[return-value]


def _indexed(item):
    i, ep = item
    return i, run_episode(ep)


def summarise(results: list[dict]) -> list[dict]:
    """One row per lux: mean credit with its interval, success with its Wilson interval."""
    rows = []
    for lux in sorted({r["env_kwargs"]["lux"] for r in results}, reverse=True):
        sel = [r for r in results if r["env_kwargs"]["lux"] == lux]
        scores = [r["score"] for r in sel]
        wins = sum(r["is_success"] for r in sel)
        lo, hi = bootstrap_mean_interval(scores)
        slo, shi = wilson_interval(wins, len(sel))
        rows.append({
            "lux": lux,
            "n": len(sel),
            "mean_score_pct": 100 * float(np.mean(scores)),
            "score_ci95_pct": [100 * lo, 100 * hi],
            "success_pct": 100 * wins / len(sel),
            "success_ci95_pct": [100 * slo, 100 * shi],
            "mean_steps": float(np.mean([r["steps"] for r in sel])),
            "events_per_s": float(np.sum([r["events"] for r in sel]) / np.sum([r["sim_time_s"] for r in sel])),
        })
    return rows


def format_table(task: str, rows: list[dict], what: str) -> str:
    """The paper-style table: methods x lux, cells = mean partial credit %, n and 95 % CI."""
    head = f"{task}, {what}: partial credit % (n, 95% CI)"
    cols = [f"{r['lux']:g} lux" for r in rows]
    width = max(24, *(len(c) for c in cols))
    lines = [head, "", f"{'method':<18}" + "".join(f"{c:>{width}}" for c in cols)]
    cells = [
        f"{r['mean_score_pct']:.0f} (n={r['n']}, {r['score_ci95_pct'][0]:.0f}-{r['score_ci95_pct'][1]:.0f})"
        for r in rows
    ]
    lines.append(f"{'scripted expert':<18}" + "".join(f"{c:>{width}}" for c in cells))
    succ = [f"{r['success_pct']:.0f}% ({r['success_ci95_pct'][0]:.0f}-{r['success_ci95_pct'][1]:.0f})" for r in rows]
    lines.append(f"{'  success':<18}" + "".join(f"{c:>{width}}" for c in succ))
    ev = [f"{r['events_per_s'] / 1e3:.0f}k ev/s" for r in rows]
    lines.append(f"{'  events':<18}" + "".join(f"{c:>{width}}" for c in ev))
    return "\n".join(lines)


def plan(env_id: str, lux_levels, configs=None, seeds=None, env_kwargs=None) -> list[ExpertEpisode]:
    """Episodes for every lux x (fixed configuration | random seed)."""
    base = dict(env_kwargs or {})
    episodes = []
    for lux in lux_levels:
        kwargs = {**base, "lux": float(lux)}
        for i in configs or ():
            episodes.append(ExpertEpisode(env_id, kwargs, seed=int(i), options={"config": int(i)}))
        for s in seeds or ():
            episodes.append(ExpertEpisode(env_id, kwargs, seed=int(s)))
    return episodes


def run(env_id: str, lux_levels, configs=None, seeds=None, workers=None, progress=True, env_kwargs=None) -> dict:
    episodes = plan(env_id, lux_levels, configs, seeds, env_kwargs)
    start = time.perf_counter()
    results = run_episodes(episodes, workers, progress)
    wall = time.perf_counter() - start
    return {
        "benchmark": "expert",
        "env_id": env_id,
        "lux_levels": list(lux_levels),
        "configs": list(configs or []),
        "seeds": list(seeds or []),
        "workers": workers or os.cpu_count(),
        "wall_s": wall,
        "episodes_per_hour": 3600 * len(results) / wall if wall > 0 else None,
        "context": run_context(),
        "rows": summarise(results),
        "episodes": results,
    }
