"""GPU check, for machines with a CUDA GPU (the test suite never needs one): E-VLA on SmolVLA at
the paper's size trained for a few hundred steps (steps/s, peak memory), the small family's study
policies trained on the same device (steps/s), then the env rendered and simulated through EGL
(control steps/s in 1 and in 16 processes at once).

    MUJOCO_GL=egl python benchmarks/smolvla_gpu_check.py --steps 300 --batch-size 32 --json out.json
    MUJOCO_GL=egl python benchmarks/smolvla_gpu_check.py --vlm /path/to/SmolVLM2-500M-Video-Instruct

``--device cpu`` runs the same code on the CPU (a smoke test of the check itself, with a few
steps: ``tests/test_gpu_bundle.py`` runs it so in a venv made like the GPU machine's).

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
import multiprocessing
import os
import tempfile
import time
from pathlib import Path


def _count(parameters) -> int:
    return sum(p.numel() for p in parameters)


def train_check(args) -> dict:
    import torch

    from evla_sim.policies.smolvla_evla import SmolVLAEvlaConfig, SmolVLAEvlaPolicy
    from evla_sim.policies.smolvla_evla.processor_smolvla_evla import make_smolvla_evla_pre_post_processors
    from evla_sim.policies.smolvla_evla.tiny_vlm import SMOLVLM2_500M_SHAPES, tiny_smolvla_options, write_tiny_smolvlm

    if args.tiny:  # the smoke test's: a tiny random VLM and adapter, 64x64 padding
        vlm = str(write_tiny_smolvlm(tempfile.mkdtemp(prefix="tiny_smolvlm_")))
        options = tiny_smolvla_options(vlm)
    else:
        vlm = args.vlm or str(
            write_tiny_smolvlm(tempfile.mkdtemp(prefix="smolvlm2_500m_like_"), **SMOLVLM2_500M_SHAPES)
        )
        options = {"vlm_model_name": vlm}
    config = SmolVLAEvlaConfig(**options, load_vlm_weights=bool(args.vlm), train_stage=args.stage, device=args.device)
    policy = SmolVLAEvlaPolicy(config).to(args.device)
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
    result = _time_training(policy, batch, policy.get_optim_params(), config.optimizer_lr, args)
    return {
        "vlm": vlm
        if args.vlm
        else "tiny random VLM (smoke test)"
        if args.tiny
        else "random stand-in of SmolVLM2-500M's shapes",
        "stage": args.stage,
        **result,
        "parameters": _count(policy.parameters()),
        "adapter_parameters": _count(policy.event_adapter.parameters()),
        "trainable_parameters": _count(policy.get_optim_params()),
    }


def _synchronize(device: str) -> None:
    import torch

    if device == "cuda":
        torch.cuda.synchronize()


def _time_training(policy, batch: dict, parameters, lr: float, args) -> dict:
    """``args.steps`` AdamW steps of ``policy`` on one fixed ``batch`` after ``args.warmup``
    untimed ones, under bf16 autocast unless ``--no-bf16``: steps/s, samples/s, peak memory."""
    import torch

    optimizer = torch.optim.AdamW(parameters, lr=lr)
    policy.train()
    if args.device == "cuda":
        torch.cuda.reset_peak_memory_stats()

    def step():
        with torch.autocast(args.device, dtype=torch.bfloat16, enabled=args.bf16):
            loss, _ = policy.forward(dict(batch))
        loss.backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)
        return loss

    for _ in range(args.warmup):
        step()
    _synchronize(args.device)
    start = time.perf_counter()
    for _ in range(args.steps):
        loss = step()
    _synchronize(args.device)
    seconds = time.perf_counter() - start
    return {
        "batch_size": args.batch_size,
        "bf16_autocast": args.bf16,
        "steps": args.steps,
        "steps_per_s": args.steps / seconds,
        "samples_per_s": args.steps * args.batch_size / seconds,
        "peak_memory_gib": torch.cuda.max_memory_allocated() / 2**30 if args.device == "cuda" else None,
        "final_loss": float(loss.detach()),
        "device": torch.cuda.get_device_name(0) if args.device == "cuda" else args.device,
    }


def small_policies_check(args) -> dict:
    """The small family's study policies (the CNN image-only policy and the adapter's Event and
    Joint stages, :mod:`evla_sim.bench.paper.study`) trained on random batches of the study's
    shapes (128x96 frames) on the device."""
    import torch
    from train_speed import make_batch  # benchmarks/train_speed.py, beside this script

    from evla_sim.bench.paper.study import ADAPTER_GATE, CNN, EVENT_STAGE, JOINT_STAGE, REPLAN
    from evla_sim.policies.evla import EvlaConfig, EvlaPolicy

    configs = {
        "image_only": EvlaConfig(fusion="image", **{**REPLAN, **CNN}),
        "adapter_events_stage": EvlaConfig(fusion="adapter", **{**REPLAN, **CNN, **ADAPTER_GATE, **EVENT_STAGE}),
        "adapter_joint_stage": EvlaConfig(fusion="adapter", **{**REPLAN, **CNN, **ADAPTER_GATE, **JOINT_STAGE}),
    }
    out = {}
    for name, config in configs.items():
        torch.manual_seed(0)
        policy = EvlaPolicy(config).to(args.device)
        batch = {k: v.to(args.device) for k, v in make_batch(config, args.batch_size).items()}
        out[name] = {
            **_time_training(policy, batch, policy.get_optim_params(), 1e-4, args),
            "parameters": _count(policy.parameters()),
        }
    return out


def _env_worker(steps: int, index: int, barrier, results) -> None:
    """One process: make the env, wait for the others, run the scripted expert ``steps``
    control steps (configuration ``index % 10``), report its steps and seconds."""
    import gymnasium as gym

    import evla_sim  # noqa: F401  (registers EVLA/*)
    from evla_sim.experts import for_env
    from evla_sim.rollout import run_episode

    env = gym.make("EVLA/PickPlace-v0")
    try:
        env.reset(seed=index)
        barrier.wait()
        start = time.perf_counter()
        outcome = run_episode(env, for_env(env), seed=index, options={"config": index % 10}, max_steps=steps)
        results.put((index, outcome.steps, time.perf_counter() - start, outcome.score))
    finally:
        env.close()


def env_check(steps: int, processes: int) -> dict:
    """The scripted expert through the full env (render + sensor + physics, EGL rendering) in
    ``processes`` processes at once, started together: control steps/s in all and per process."""
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(processes), context.Queue()
    workers = [context.Process(target=_env_worker, args=(steps, i, barrier, results)) for i in range(processes)]
    for w in workers:
        w.start()
    reports = [results.get(timeout=600) for _ in workers]
    for w in workers:
        w.join()
    total_steps = sum(r[1] for r in reports)
    return {
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "processes": processes,
        "control_steps": total_steps,
        "control_steps_per_s": total_steps / max(r[2] for r in reports),
        "control_steps_per_s_per_process": [round(r[1] / r[2], 2) for r in sorted(reports)],
        "scores": [r[3] for r in sorted(reports)],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vlm", default=None, help="a local SmolVLM2 folder with weights (default: random stand-in)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--stage", choices=("events", "joint"), default="joint")
    parser.add_argument("--no-bf16", dest="bf16", action="store_false")
    parser.add_argument("--env-steps", type=int, default=300, help="control steps per env process")
    parser.add_argument("--processes", type=int, nargs="+", default=[1, 16], help="env processes at once, per run")
    parser.add_argument("--device", default="cuda", help="cuda, or cpu for a smoke test of this script")
    parser.add_argument("--tiny", action="store_true", help="a tiny SmolVLA (the smoke test's), not the paper's size")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    import torch

    if args.device == "cuda" and not torch.cuda.is_available():
        print("no CUDA GPU: nothing to check here (the test suite covers the CPU paths)")
        return 2
    result = {
        "train": train_check(args),
        "small_policies": small_policies_check(args),
        "env": [env_check(args.env_steps, n) for n in args.processes],
    }
    print(json.dumps(result, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
