"""Success rate of the scripted Pick-Place expert, physics only (no rendering).

Runs the scripted expert (`--expert timed`, the default, or `markovian`) of
`tasks/pick_place.json` (`evla_sim.experts.expert_from_spec`) on the
task's 10 fixed configurations and on `--seeds` random spawns (cube xy and yaw drawn from the
task's spawn region with `numpy.random.default_rng(seed)`, one Generator per seed), at 30 Hz
control with the env's physics step (`evla_sim.sim.timing`: 17 steps of 1/510 s per control
step), and prints success rates (with a Wilson 95% interval) and the mean time to success.
Success = the cube rests inside the cup, untouched by the arm, within the task's time limit
(`evla_sim.sim.stages.cube_in_cup`); "picked" = lifted >= the task's `min_lift_m` (2 cm) while
held between both finger pads.

Usage:
    PYTHONPATH=. python benchmarks/expert_physics_success.py [--seeds 50] [--first-seed 0]
        [--recovery]   # also start each random episode from a random arm pose near home
        [--expert markovian]
"""

from __future__ import annotations

import argparse
import math
import platform
import time

import mujoco
import numpy as np

from evla_sim.envs.task_spec import TaskSpec, load_task_spec
from evla_sim.experts import EXPERT_KINDS, expert_from_spec
from evla_sim.robot import CONTROL_HZ
from evla_sim.sim import scene, so100, stages
from evla_sim.sim.poses import sample_arm_pose
from evla_sim.sim.timing import PHYSICS_DT_S, SUBSTEPS_PER_CONTROL


def build_model(spec: TaskSpec, cube_xy, cube_yaw: float, color: str) -> mujoco.MjModel:
    """The Pick-Place scene with the cube at ``cube_xy`` (m), ``cube_yaw`` (rad)."""
    cube, cup = spec.objects[0], spec.cups[0]
    return scene.build_scene(
        cubes=[
            scene.CubeSpec(
                cube.name,
                scene.color_rgba(color),
                cube.size_m,
                cube.mass_kg,
                xy_m=tuple(cube_xy),
                yaw_rad=float(cube_yaw),
            )
        ],
        cups=[scene.CupSpec(cup.name, xy_m=cup.xy_m, inner_radius_m=cup.inner_radius_m, height_m=cup.height_m)],
        table_height_m=spec.table_height_m,
    )


def run_episode(spec: TaskSpec, cube_xy, cube_yaw, color: str, arm_q=None, kind: str = "timed") -> dict:
    """One physics-only episode; returns success, picked and time to success (s)."""
    h = spec.table_height_m
    model = build_model(spec, cube_xy, cube_yaw, color)
    if model.opt.timestep != PHYSICS_DT_S:
        raise ValueError(f"scene timestep {model.opt.timestep} s is not the env's {PHYSICS_DT_S} s")
    data = mujoco.MjData(model)
    scene.reset_to_home(model, data)
    act = so100.actuator_ids(model)
    if arm_q is not None:
        data.qpos[so100.joint_qpos_addresses(model)] = arm_q
        data.ctrl[act] = arm_q
        mujoco.mj_forward(model, data)
    for _ in range(50):  # settle at the initial pose
        mujoco.mj_step(model, data)
    cube, cup = spec.objects[0].name, spec.cups[0].name
    expert = expert_from_spec(model, data, spec, kind=kind)
    min_lift_m = expert.jobs[0].min_lift_m
    picked = False
    n_steps = int(spec.time_limit_s * CONTROL_HZ)
    for k in range(n_steps):
        action = expert()
        data.ctrl[act] = so100.lerobot_to_radians(action.astype(np.float64))
        for _ in range(SUBSTEPS_PER_CONTROL):
            mujoco.mj_step(model, data)
        if not picked:
            picked = stages.cube_lifted(data, cube, h, min_lift_m) and stages.cube_between_fingers(model, data, cube)
        if stages.cube_in_cup(model, data, cube, cup):
            return {"success": True, "picked": picked, "time_s": (k + 1) / CONTROL_HZ}
    return {"success": False, "picked": picked, "time_s": None}


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for k successes out of n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - half), min(1.0, c + half))


def summarize(name: str, results: list[dict]) -> str:
    n = len(results)
    k = sum(r["success"] for r in results)
    picked = sum(r["picked"] for r in results)
    times = [r["time_s"] for r in results if r["success"]]
    lo, hi = wilson(k, n)
    mean_t = f"{np.mean(times):.2f} s" if times else "n/a"
    return (
        f"{name}: success {k}/{n} = {k / n:.0%} (95% CI {lo:.0%}-{hi:.0%}), "
        f"picked {picked}/{n}, mean time to success {mean_t}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=50, help="number of random episodes")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--recovery", action="store_true", help="random episodes start from a random arm pose")
    parser.add_argument("--expert", choices=EXPERT_KINDS, default="timed", help="the scripted expert")
    args = parser.parse_args()

    spec = load_task_spec("pick_place.json")
    cube = spec.objects[0]
    print(
        f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()},"
        f" {platform.machine()}; task {spec.task} v{spec.version};"
        f" {SUBSTEPS_PER_CONTROL} physics steps of {PHYSICS_DT_S * 1e3:.3f} ms per control step;"
        f" the {args.expert} expert"
    )
    t0 = time.perf_counter()
    fixed = []
    for cfg in spec.fixed_configurations:
        p = cfg.objects[cube.name]
        r = run_episode(spec, p.xy_m, p.yaw_rad, p.color, kind=args.expert)
        fixed.append(r)
        print(f"  fixed {cfg.id}: {r}")
    print(summarize("fixed configurations", fixed))

    region = spec.spawn_region
    rand = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        rng = np.random.default_rng(seed)
        xy = (rng.uniform(*region.x_m), rng.uniform(*region.y_m))
        yaw = rng.uniform(*region.yaw_rad)
        color = cube.colors[int(rng.integers(len(cube.colors)))]
        arm_q = None
        if args.recovery:
            probe = scene.pick_place_scene(color, cube.size_m, spec.cups[0].xy_m, xy, yaw)
            arm_q = sample_arm_pose(probe, rng)
        r = run_episode(spec, xy, yaw, color, arm_q, args.expert)
        rand.append(r)
        if not r["success"]:
            print(f"  seed {seed} failed: cube xy {np.round(xy, 3)}, yaw {yaw:.2f}: {r}")
    print(summarize(f"random seeds {args.first_seed}..{args.first_seed + args.seeds - 1}", rand))
    print(f"wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
