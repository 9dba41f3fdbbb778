"""Mesa llvmpipe's rasteriser threads against env workers: which gives more env steps per second.

With ``MUJOCO_GL=egl`` and no GPU, MuJoCo renders on Mesa's llvmpipe, which rasterises in
``LP_NUM_THREADS`` threads (Mesa's environment variable; default: one per CPU; 0 rasterises in
the calling thread; https://docs.mesa3d.org/envvars.html#llvmpipe-driver-environment-variables).
Each env also runs its DAVIS346 in a helper thread. So on a small machine, more render threads
per env and more envs side by side compete for the same cores.

For each LP_NUM_THREADS value and each number of workers W, W processes each step
EVLA/PickPlace-v0 through the same smooth joint sweep as ``evla-bench env`` (full pipeline:
physics, adaptive renders, sensor) at the same time; reported: the total control steps per second
of the W processes (the throughput a pool of W workers gets), and per process the ms per render
with the renderer alone (from a render-only replay inside the process). Every process is fresh
(the variable is read when the GL context is made).

Usage::

    python benchmarks/render_threads.py --json benchmarks/results/render_threads.json
    python benchmarks/render_threads.py --threads 0 2 --workers 1 2 --steps 150 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

_WORKER = r"""
import json, os, sys, time
os.environ.setdefault("MUJOCO_GL", "egl")
import gymnasium as gym
import numpy as np
import evla_sim
from evla_sim.bench.perf.env_bench import sweep_action
from evla_sim.envs.tabletop import render_substeps
from evla_sim.robot import CONTROL_DT_S
from evla_sim.sim import so100

steps, start_at = int(sys.argv[1]), float(sys.argv[2])
env = gym.make("EVLA/PickPlace-v0", lux=20.0).unwrapped
env.reset(seed=0, options={"config": 0})
home = so100.radians_to_lerobot(env.data.ctrl[env._act], env._limits)
for k in range(10):  # warm up: numba kernels, GL context
    env.step(sweep_action(home, k * CONTROL_DT_S))
states = []
while time.time() < start_at:  # start together with the other workers
    time.sleep(0.005)
t0 = time.perf_counter()
for k in range(steps):
    _o, _r, _t, _tr, info = env.step(sweep_action(home, (k + 10) * CONTROL_DT_S))
    states.append(env._qpos_trace[[s - 1 for s in render_substeps(info["renders"])]].copy())
pipeline_s = time.perf_counter() - t0
t0 = time.perf_counter()
n_renders = 0
for trace in states:
    for qpos in trace:
        env.camera.render_uint8(qpos)
        n_renders += 1
render_s = time.perf_counter() - t0
print(json.dumps({"steps": steps, "pipeline_s": pipeline_s, "renders": n_renders, "render_s": render_s}))
"""


def measure(lp_threads: int, workers: int, steps: int) -> dict:
    """W concurrent fresh processes with LP_NUM_THREADS set; their figures and the aggregate."""
    env = dict(os.environ, LP_NUM_THREADS=str(lp_threads), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    start_at = time.time() + 15.0  # time for every worker to import and warm up
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _WORKER, str(steps), str(start_at)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        for _ in range(workers)
    ]
    runs = []
    for p in procs:
        out, _ = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"worker with LP_NUM_THREADS={lp_threads} failed (exit {p.returncode})")
        runs.append(json.loads(out.strip().splitlines()[-1]))
    slowest = max(r["pipeline_s"] for r in runs)
    return {
        "lp_num_threads": lp_threads,
        "workers": workers,
        "steps_per_worker": steps,
        "total_steps_per_s": round(sum(r["steps"] for r in runs) / slowest, 2),
        "per_worker_steps_per_s": [round(r["steps"] / r["pipeline_s"], 2) for r in runs],
        "ms_per_render_alone": [round(1e3 * r["render_s"] / r["renders"], 2) for r in runs],
        "pipeline_over_render": [round(r["pipeline_s"] / r["render_s"], 3) for r in runs],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[0, 1, 2], help="LP_NUM_THREADS values")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="numbers of concurrent workers")
    parser.add_argument("--steps", type=int, default=200, help="control steps per worker")
    parser.add_argument("--repeats", type=int, default=1, help="rounds over the whole grid (medians reported)")
    parser.add_argument("--json", metavar="FILE")
    args = parser.parse_args(argv)
    if any(t < 0 for t in args.threads) or any(w < 1 for w in args.workers) or args.steps < 10 or args.repeats < 1:
        parser.error(
            f"need threads >= 0, workers >= 1, steps >= 10, repeats >= 1; got {args.threads}, {args.workers}, "
            f"{args.steps}, {args.repeats}"
        )
    from evla_sim.provenance import run_context

    runs: dict[tuple[int, int], list[dict]] = {}
    for round_ in range(args.repeats):  # whole rounds, so that drift of the machine hits every cell alike
        for w in args.workers:
            for lp in args.threads:
                row = measure(lp, w, args.steps)
                runs.setdefault((lp, w), []).append(row)
                print(
                    f"round {round_ + 1}: LP_NUM_THREADS={lp} workers={w}: {row['total_steps_per_s']:6.1f} steps/s "
                    f"in all; ms per render alone {row['ms_per_render_alone']}; "
                    f"pipeline/render {row['pipeline_over_render']}",
                    flush=True,
                )
    rows = []
    for (lp, w), cell in runs.items():
        totals = sorted(r["total_steps_per_s"] for r in cell)
        renders = sorted(ms for r in cell for ms in r["ms_per_render_alone"])
        rows.append(
            {
                "lp_num_threads": lp,
                "workers": w,
                "median_total_steps_per_s": totals[len(totals) // 2],
                "total_steps_per_s": totals,
                "median_ms_per_render_alone": renders[len(renders) // 2],
                "runs": cell,
            }
        )
    print("\nmedians over rounds: total control steps/s (ms per render, renderer alone)")
    for r in rows:
        print(
            f"  LP_NUM_THREADS={r['lp_num_threads']} workers={r['workers']}: "
            f"{r['median_total_steps_per_s']:6.1f}  ({r['median_ms_per_render_alone']:.2f} ms)"
        )
    best = max(rows, key=lambda r: r["median_total_steps_per_s"])
    print(f"fastest: LP_NUM_THREADS={best['lp_num_threads']} with {best['workers']} worker(s)")
    if args.json:
        result = {"benchmark": "render_threads", "context": run_context(), "rows": rows, "fastest": best}
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
