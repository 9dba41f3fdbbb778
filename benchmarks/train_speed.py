"""Seconds per training step of the small family's study policies on this CPU, by variant:
float32 (as ``evla-train`` runs), channels-last memory format, bfloat16 autocast and
``torch.compile`` (inductor), each the same model, batch and optimizer step (AdamW), so the
ratios to float32 in one run say what each would buy. Inputs are random tensors of the study's
shapes (batch 32, 128x96 frames): the model's share of a step, without the cache's loading,
which ``evla-train`` reports separately (``data_s``).

Variants run interleaved in rounds (A B C ... A B C ...), so a load that comes and goes on the
machine spreads over all of them; each figure is the median over rounds.

    python benchmarks/train_speed.py --threads 2 --rounds 5 --out benchmarks/results/train_speed.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from evla_sim.bench.paper.study import CNN, EVENT_STAGE, REPLAN
from evla_sim.policies.evla import EvlaConfig, EvlaPolicy
from evla_sim.policies.evla.configuration_evla import ACTION_KEY, STATE_KEY
from evla_sim.provenance import run_context

VARIANTS = ("float32", "channels_last", "bf16_autocast", "compile")


def make_batch(config: EvlaConfig, batch_size: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = {
        k: torch.rand(batch_size, 3, config.image_height, config.image_width, generator=g) for k in config.image_keys
    }
    out[STATE_KEY] = torch.randn(batch_size, 6, generator=g)
    out[ACTION_KEY] = torch.randn(batch_size, config.chunk_size, 6, generator=g)
    return out


class Trainer:
    """One policy, its optimizer and batch, stepped under one variant."""

    def __init__(self, config: EvlaConfig, variant: str, batch_size: int):
        torch.manual_seed(0)
        self.policy = EvlaPolicy(config)
        self.policy.train()
        self.batch = make_batch(config, batch_size)
        self.variant = variant
        if variant == "channels_last":
            self.policy = self.policy.to(memory_format=torch.channels_last)
            self.batch = {
                k: v.contiguous(memory_format=torch.channels_last) if v.ndim == 4 else v for k, v in self.batch.items()
            }
        self.forward = torch.compile(self.policy.forward) if variant == "compile" else self.policy.forward
        self.optimizer = torch.optim.AdamW(self.policy.get_optim_params(), lr=1e-4)

    def step(self) -> float:
        t0 = time.perf_counter()
        if self.variant == "bf16_autocast":
            with torch.autocast("cpu", dtype=torch.bfloat16):
                loss, _ = self.forward(self.batch)
        else:
            loss, _ = self.forward(self.batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds of --steps steps per variant")
    p.add_argument("--steps", type=int, default=10, help="timed steps per variant and round")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--variants", nargs="+", choices=VARIANTS, default=list(VARIANTS))
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    policies = {
        "image_only": EvlaConfig(fusion="image", **{**REPLAN, **CNN}),
        "adapter_events_stage": EvlaConfig(fusion="adapter", **{**REPLAN, **CNN, **EVENT_STAGE}),
    }
    results: dict = {}
    for name, config in policies.items():
        trainers, warm_s = {}, {}
        for variant in args.variants:
            t0 = time.perf_counter()
            trainers[variant] = Trainer(config, variant, args.batch_size)
            for _ in range(3):  # warm-up; compiles for "compile"
                trainers[variant].step()
            warm_s[variant] = time.perf_counter() - t0
        times = {v: [] for v in args.variants}
        for _ in range(args.rounds):
            for variant, trainer in trainers.items():
                times[variant].append(statistics.median(trainer.step() for _ in range(args.steps)))
        base = statistics.median(times["float32"]) if "float32" in times else None
        results[name] = {
            v: {
                "s_per_step": round(statistics.median(t), 4),
                "vs_float32": None if base is None else round(statistics.median(t) / base, 3),
                "warmup_s": round(warm_s[v], 1),
            }
            for v, t in times.items()
        }
        for v, r in results[name].items():
            print(f"{name:22s} {v:14s} {r['s_per_step']:.4f} s/step  x{r['vs_float32']}  (warm-up {r['warmup_s']} s)")
    record = {
        "command": "python benchmarks/train_speed.py "
        + " ".join(
            f"--{k.replace('_', '-')} {' '.join(v) if isinstance(v, list) else v}"
            for k, v in vars(args).items()
            if k != "out" and v is not None
        ),
        "context": run_context(),
        "threads": args.threads,
        "batch_size": args.batch_size,
        "results": results,
    }
    if args.out:
        args.out.write_text(json.dumps(record, indent=1) + "\n")


if __name__ == "__main__":
    main()
