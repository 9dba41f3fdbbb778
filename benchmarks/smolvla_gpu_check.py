"""GPU check, for machines with a CUDA GPU (the test suite never needs one): E-VLA on SmolVLA at
the paper's size trained for a few hundred steps (steps/s, peak memory), then the env rendered
and simulated through EGL (control steps/s).

    MUJOCO_GL=egl python benchmarks/smolvla_gpu_check.py --steps 300 --batch-size 32 --json out.json
    MUJOCO_GL=egl python benchmarks/smolvla_gpu_check.py --vlm /path/to/SmolVLM2-500M-Video-Instruct

Without ``--vlm`` the VLM is a random stand-in of SmolVLM2-500M's shapes written by
:func:`evla_sim.policies.smolvla_evla.tiny_vlm.write_tiny_smolvlm` (same layer sizes, tiny
vocabulary): the speed and memory of the real model, not its behaviour. With ``--vlm`` (a local
folder with the real weights) it loads them (``load_vlm_weights=True``). The adapter is the
paper's (384-d, 4 blocks after SigLIP layers 3/6/9/12, ~13.3 M parameters); the batch is random
(the APS frame, the event frame, state, a 50-step chunk) at the env's 346x260, padded to 512x512
by SmolVLA. Paper: "E-VLA: Event-Augmented Vision-Language-Action Model for Dark and Blurred
Scenes" (Event stage: lr 5e-4, batch 128; Joint stage: lr 1e-4, batch 128).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time


def _count(parameters) -> int:
    return sum(p.numel() for p in parameters)


def train_check(args) -> dict:
    import torch

    from evla_sim.policies.smolvla_evla import SmolVLAEvlaConfig, SmolVLAEvlaPolicy
    from evla_sim.policies.smolvla_evla.processor_smolvla_evla import make_smolvla_evla_pre_post_processors
    from evla_sim.policies.smolvla_evla.tiny_vlm import SMOLVLM2_500M_SHAPES, write_tiny_smolvlm

    vlm = args.vlm or str(write_tiny_smolvlm(tempfile.mkdtemp(prefix="smolvlm2_500m_like_"), **SMOLVLM2_500M_SHAPES))
    config = SmolVLAEvlaConfig(
        vlm_model_name=vlm, load_vlm_weights=bool(args.vlm), train_stage=args.stage, device="cuda"
    )
    policy = SmolVLAEvlaPolicy(config).to("cuda")
    stats = {
        "observation.state": {"mean": torch.zeros(6), "std": torch.ones(6)},
        "action": {"mean": torch.zeros(6), "std": torch.ones(6)},
    }
    pre, _post = make_smolvla_evla_pre_post_processors(config, stats)
    b = args.batch_size
    raw = {
        "observation.images.wrist": torch.rand(b, 3, 260, 346),
        "observation.images.wrist_events": torch.rand(b, 3, 260, 346),
        "observation.state": torch.randn(b, 6),
        "action": torch.randn(b, config.chunk_size, 6),
        "task": ["Pick up the red cube and place it in the cup."] * b,
    }
    batch = pre(raw)
    optimizer = torch.optim.AdamW(policy.get_optim_params(), lr=config.optimizer_lr)
    policy.train()
    torch.cuda.reset_peak_memory_stats()

    def step():
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=args.bf16):
            loss, _ = policy.forward(dict(batch))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        return loss

    for _ in range(args.warmup):
        step()
    torch.cuda.synchronize()
    start = time.perf_counter()
    for _ in range(args.steps):
        loss = step()
    torch.cuda.synchronize()
    seconds = time.perf_counter() - start
    return {
        "vlm": vlm if args.vlm else "random stand-in of SmolVLM2-500M's shapes",
        "stage": args.stage,
        "batch_size": b,
        "bf16_autocast": args.bf16,
        "steps": args.steps,
        "steps_per_s": args.steps / seconds,
        "samples_per_s": args.steps * b / seconds,
        "peak_memory_gib": torch.cuda.max_memory_allocated() / 2**30,
        "final_loss": float(loss.detach()),
        "parameters": _count(policy.parameters()),
        "adapter_parameters": _count(policy.event_adapter.parameters()),
        "trainable_parameters": _count(policy.get_optim_params()),
        "gpu": torch.cuda.get_device_name(0),
    }


def env_check(steps: int) -> dict:
    """The scripted expert through the full env (render + sensor + physics), EGL rendering."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers EVLA/*)
    from evla_sim.experts import for_env
    from evla_sim.rollout import run_episode

    env = gym.make("EVLA/PickPlace-v0")
    try:
        start = time.perf_counter()
        outcome = run_episode(env, for_env(env), seed=0, options={"config": 0}, max_steps=steps)
        seconds = time.perf_counter() - start
    finally:
        env.close()
    return {
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "control_steps": outcome.steps,
        "control_steps_per_s": outcome.steps / seconds,
        "score": outcome.score,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vlm", default=None, help="a local SmolVLM2 folder with weights (default: random stand-in)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--stage", choices=("events", "joint"), default="joint")
    parser.add_argument("--no-bf16", dest="bf16", action="store_false")
    parser.add_argument("--env-steps", type=int, default=300)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    import torch

    if not torch.cuda.is_available():
        print("no CUDA GPU: nothing to check here (the test suite covers the CPU paths)")
        return 2
    result = {"train": train_check(args), "env": env_check(args.env_steps)}
    print(json.dumps(result, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
