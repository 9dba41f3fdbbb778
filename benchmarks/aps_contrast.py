"""How much of the scene the APS frame still shows as the light falls: the cube's and the cup's
mean colour against the table's (their Euclidean RGB distance) and the share of black pixels
(all three channels 0), per lux, with the arm at home on the fixed Pick-Place configurations (the view of a policy's first
chunk).

    python benchmarks/aps_contrast.py --json benchmarks/results/aps_contrast.json

Object pixels are found by MuJoCo's segmentation render of the same camera (geom ids), so the
masks are exact; every value is in 8-bit ADC counts (0-255) of the uint8 RGB frame.
"""

from __future__ import annotations

import argparse
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.provenance import run_context

LUX = (200, 100, 75, 40, 35, 30, 25, 20, 15, 10)


def masks(env) -> dict[str, np.ndarray]:
    """Pixel masks of the cube, the cup and the table in the wrist camera's current view."""
    u = env.unwrapped
    renderer = mujoco.Renderer(u.model, u.sensor_config.height, u.sensor_config.width)
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(u.data, camera="wrist")
        seg = renderer.render()[..., 0]  # geom id per pixel (-1: none)
    finally:
        renderer.close()
    names = {i: mujoco.mj_id2name(u.model, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in np.unique(seg) if i >= 0}
    body_of = {i: mujoco.mj_id2name(u.model, mujoco.mjtObj.mjOBJ_BODY, u.model.geom_bodyid[i]) or "" for i in names}
    pick = lambda test: np.isin(seg, [i for i in names if test(names[i], body_of[i])])
    return {
        "cube": pick(lambda g, b: "cube" in b),
        "cup": pick(lambda g, b: "cup" in b),
        "table": pick(lambda g, b: g == "table_top"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--configs", type=int, nargs="+", default=list(range(10)))
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    rows = []
    for lux in LUX:
        env = gym.make("EVLA/PickPlace-v0", lux=float(lux))
        per = {"cube": [], "cup": [], "table": [], "black": []}
        for config in args.configs:
            obs, _ = env.reset(seed=0, options={"config": config})
            m = masks(env)
            rgb = obs["image"].astype(np.float64)
            for key in ("cube", "cup", "table"):
                if m[key].any():
                    per[key].append(rgb[m[key]].mean(axis=0))
            per["black"].append(float((obs["image"].max(axis=2) == 0).mean()))
        env.close()
        row = {"lux": lux, "black_fraction": float(np.mean(per["black"]))}
        for key in ("cube", "cup", "table"):
            row[f"{key}_rgb"] = np.mean(per[key], axis=0).round(3).tolist()
        for key in ("cube", "cup"):  # Euclidean RGB distance of the object's mean colour from the table's
            row[f"{key}_table_contrast"] = float(np.linalg.norm(np.subtract(row[f"{key}_rgb"], row["table_rgb"])))
        rows.append(row)
        fmt = lambda v: "(" + ", ".join(f"{c:5.1f}" for c in v) + ")"
        print(
            f"{lux:>5} lux  cube {fmt(row['cube_rgb'])}  table {fmt(row['table_rgb'])}  "
            f"cube-table {row['cube_table_contrast']:5.2f}  cup-table {row['cup_table_contrast']:5.2f}  "
            f"black pixels {100 * row['black_fraction']:5.1f} %",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {"benchmark": "aps_contrast", "configs": args.configs, "rows": rows, "context": run_context()},
                f,
                indent=1,
            )
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
