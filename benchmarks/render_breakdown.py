"""Where a wrist-camera render's time goes: the env's own renderer (``mujoco.Renderer``, which
``evla_sim.sim.camera.WristCamera`` uses unchanged) at 346x260, split into MuJoCo's steps.

Per render, medians over ``--renders`` renders of the scripted expert's Pick-Place states:
``update_scene`` (``mjv_updateScene``: the scene's geoms from the physics state, CPU),
``mjr_render`` (the OpenGL commands issued), ``glFinish`` (the rasterisation itself, which Mesa's
llvmpipe does on the CPU when the commands are flushed), ``mjr_readPixels`` (the framebuffer back
into numpy) and the vertical flip ``mujoco.Renderer.render`` makes (a copy). The total is
compared with ``WristCamera.render_uint8`` on the same states. The steps call MuJoCo's functions
on the renderer's own scene and context (its private ``_scene``, ``_rect`` and ``_mjr_context``).

    MUJOCO_GL=egl python benchmarks/render_breakdown.py --renders 200 --json benchmarks/results/render_breakdown.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--renders", type=int, default=200)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)

    import gymnasium as gym
    import mujoco
    import numpy as np
    from OpenGL import GL

    import evla_sim  # noqa: F401  (registers EVLA/*)
    from evla_sim.experts import for_env
    from evla_sim.provenance import run_context

    env = gym.make("EVLA/PickPlace-v0")
    try:
        expert = for_env(env)
        obs, _ = env.reset(seed=0, options={"config": 3})
        expert.reset()
        states = []
        inner = env.unwrapped
        while len(states) < args.renders:
            obs, _, terminated, truncated, _ = env.step(expert(obs))
            states.append(inner.data.qpos.copy())
            if terminated or truncated:
                obs, _ = env.reset(seed=len(states), options={"config": 3})
                expert.reset()
        camera = inner.camera
        camera.render_uint8(states[0])  # makes the renderer and its GL context
        renderer = camera._renderer
        parts = {k: [] for k in ("update_scene", "mjr_render", "glFinish", "mjr_readPixels", "flip_copy")}
        whole = []
        buffer = np.empty((camera.height, camera.width, 3), np.uint8)
        for qpos in states:
            camera._set_state(qpos)
            t0 = time.perf_counter()
            renderer.update_scene(camera._data, camera=camera.camera_id)
            t1 = time.perf_counter()
            mujoco.mjr_render(renderer._rect, renderer._scene, renderer._mjr_context)
            t2 = time.perf_counter()
            GL.glFinish()
            t3 = time.perf_counter()
            mujoco.mjr_readPixels(buffer, None, renderer._rect, renderer._mjr_context)
            t4 = time.perf_counter()
            np.flipud(buffer).copy()
            t5 = time.perf_counter()
            for key, a, b in zip(parts, (t0, t1, t2, t3, t4), (t1, t2, t3, t4, t5), strict=True):
                parts[key].append(b - a)
            start = time.perf_counter()
            camera.render_uint8(qpos)
            whole.append(time.perf_counter() - start)
        gl = camera.gl_renderer()
    finally:
        env.close()
    ms = {k: round(1e3 * statistics.median(v), 3) for k, v in parts.items()}
    result = {
        "command": "python benchmarks/render_breakdown.py --renders " + str(args.renders),
        "context": run_context(),
        "size": [346, 260],
        "gl_renderer": gl,
        "renders": args.renders,
        "ms_median": ms,
        "sum_of_parts_ms": round(sum(ms.values()), 3),
        "render_uint8_ms_median": round(1e3 * statistics.median(whole), 3),
    }
    print(json.dumps({k: v for k, v in result.items() if k != "context"}, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
