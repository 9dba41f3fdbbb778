"""``evla-bench env``: speed and memory of EVLA/PickPlace-v0's full pipeline.

A 1000-step episode (33 s) of the arm sweeping smoothly through the workspace (shoulder pan,
elbow and wrist sinusoids at 0.15-0.4 Hz) is stepped through the full env: physics, adaptive
rendering, DAVIS346 (APS + DVS with noise), observation. Then the same renders are replayed from
the recorded physics states with the renderer alone: the floor. Reported: control steps per
second of both (measured in alternating blocks of 50 steps), their ratio (target <= 1.25),
renders per step, and the process's resident
memory at steps 100, 500 and 1000 (it must not grow with episode length).
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from evla_sim.provenance import run_context
from evla_sim.robot import CONTROL_DT_S


@dataclass(frozen=True)
class EnvBenchConfig:
    env_id: str = "EVLA/PickPlace-v0"
    lux: float = 20.0
    steps: int = 1000
    seed: int = 0

    def __post_init__(self):
        if self.steps < 100:
            raise ValueError(f"steps must be >= 100; got {self.steps!r}")


def _rss_mb() -> float:
    """Current resident set size of this process, MiB (Linux /proc)."""
    pages = int(Path("/proc/self/statm").read_text().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def sweep_action(home: np.ndarray, t_s: float) -> np.ndarray:
    """A smooth joint-space sweep around ``home`` (LeRobot units: degrees, gripper 0-100)."""
    a = home.astype(np.float64).copy()
    a[0] += 35.0 * np.sin(2 * np.pi * 0.15 * t_s)
    a[2] += 15.0 * np.sin(2 * np.pi * 0.25 * t_s)
    a[3] += 15.0 * np.sin(2 * np.pi * 0.4 * t_s + 1.0)
    a[4] += 30.0 * np.sin(2 * np.pi * 0.2 * t_s)
    a[5] = 50.0 + 40.0 * np.sin(2 * np.pi * 0.3 * t_s)
    return a.astype(np.float32)


def run(cfg: EnvBenchConfig, progress: bool = True) -> dict:
    import gymnasium as gym

    import evla_sim  # noqa: F401
    from evla_sim.envs.tabletop import render_substeps
    from evla_sim.sim import so100

    env = gym.make(cfg.env_id, lux=cfg.lux).unwrapped  # no wrappers: the pipeline itself
    env.reset(seed=cfg.seed, options={"config": 0})
    home = so100.radians_to_lerobot(env.data.ctrl[env._act], env._limits)
    renders, rss = [], {}
    step_s, render_s = [], []
    camera = env.camera
    bar = tqdm(total=cfg.steps, desc="pipeline steps", disable=not progress)
    for block_start in range(0, cfg.steps, 50):
        # alternate 50 pipeline steps with a render-only replay of the same renders, so that
        # the machine's speed drifting (shared cores) affects both sides alike
        traces = []
        for k in range(block_start, min(block_start + 50, cfg.steps)):
            action = sweep_action(home, k * CONTROL_DT_S)
            start = time.perf_counter()
            _obs, _, _, _, info = env.step(action)
            step_s.append(time.perf_counter() - start)
            n = info["renders"]
            renders.append(n)
            traces.append(env._qpos_trace[[s - 1 for s in render_substeps(n)]].copy())
            if k + 1 in (100, 500, 1000) or k + 1 == cfg.steps:
                rss[str(k + 1)] = round(_rss_mb(), 1)
            bar.update()
        for states in traces:
            start = time.perf_counter()
            for qpos in states:
                camera.render_uint8(qpos)
            render_s.append(time.perf_counter() - start)
    bar.close()
    renderer = camera.gl_renderer()
    env.close()
    pipeline_total, render_total = float(np.sum(step_s)), float(np.sum(render_s))
    return {
        "benchmark": "env",
        "config": dataclasses.asdict(cfg),
        "context": run_context(),
        "steps": cfg.steps,
        "pipeline_steps_per_s": cfg.steps / pipeline_total,
        "render_only_steps_per_s": cfg.steps / render_total,
        "pipeline_over_render_ratio": pipeline_total / render_total,
        "target_ratio": 1.25,
        "renders_per_step_mean": float(np.mean(renders)),
        "renders_per_step_histogram": {str(v): int(c) for v, c in zip(*np.unique(renders, return_counts=True))},
        "ms_per_render": 1e3 * render_total / float(np.sum(renders)),
        "gl_renderer": renderer,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "lp_num_threads": os.environ.get("LP_NUM_THREADS"),
        "rss_mb_at_step": rss,
        "rss_growth_mb_100_to_end": rss[str(cfg.steps)] - rss["100"],
    }


def format_table(result: dict) -> str:
    r = result
    lp = r.get("lp_num_threads") or "unset"
    lines = [
        f"{r['config']['env_id']} at {r['config']['lux']:g} lux, {r['steps']} steps of a smooth joint sweep",
        f"  full pipeline        {r['pipeline_steps_per_s']:7.1f} control steps/s",
        f"  rendering alone      {r['render_only_steps_per_s']:7.1f} control steps/s  ({r['ms_per_render']:.1f} ms per render)",
        f"  pipeline / rendering {r['pipeline_over_render_ratio']:7.2f}   (target <= {r['target_ratio']})",
        f"  renders per step     {r['renders_per_step_mean']:7.2f}   histogram {r['renders_per_step_histogram']}",
        f"  renderer             {r.get('gl_renderer')} (MUJOCO_GL={r.get('mujoco_gl')}, LP_NUM_THREADS={lp})",
        f"  resident memory MiB  {r['rss_mb_at_step']}  (growth after step 100: {r['rss_growth_mb_100_to_end']:+.1f})",
    ]
    return "\n".join(lines)
