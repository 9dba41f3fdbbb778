"""How much a CNN adapter's fusion adds to the image features, on lit and on dark inputs.

For random samples of a training cache (one with dark frames and dark events: an adapter's cache
built with ``dark_events=true``), each exported adapter's encoder is run on the samples' recorded
APS and event frames ("lit") and on their dark frames and dark events ("dark"); printed is the
mean relative energy of the event term the fusion adds, mean(Fuse_k(.)^2) / mean(F^2) averaged
over the fusion stages (``CnnEncoder.forward(..., fusion_energy=True)``). A fusion that gates by
the frame adds little to lit frames and more to dark ones.

    python benchmarks/fusion_energy.py runs/cache/<key> policies/checkpoints/adapter \\
        runs/exp/policies/checkpoints/adapter_mix_lit_gate --samples 256
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from evla_sim.policies.evla.configuration_evla import DARK_EVENTS_KEY, DARK_IMAGE_KEY, EVENT_FRAME_KEY, IMAGE_KEY
from evla_sim.policies.evla.processor_evla import load_evla_checkpoint
from evla_sim.train.cache import open_cache


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cache", help="a training cache folder with dark frames and dark events")
    parser.add_argument("checkpoints", nargs="+", help="exported CNN adapters (folders)")
    parser.add_argument("--samples", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    cache = open_cache(args.cache)
    if cache.dark is None or cache.dark_events is None:
        parser.error(
            f"the cache {args.cache!r} has no dark frames or dark events: build it for an adapter with dark_events=true"
        )
    if not 1 <= args.samples <= len(cache):
        parser.error(f"--samples must be in [1, {len(cache)}]; got {args.samples}")
    rows = np.sort(np.random.default_rng(args.seed).choice(len(cache), args.samples, replace=False))
    print(f"{'policy':<40} {'lit':>8} {'dark':>8}")
    for path in args.checkpoints:
        policy, pre, _ = load_evla_checkpoint(path, device="cpu")
        if policy.config.fusion != "adapter" or policy.config.encoder != "cnn":
            parser.error(
                f"{path!r} is not a CNN adapter (fusion={policy.config.fusion!r}, encoder={policy.config.encoder!r})"
            )
        policy.eval()
        batch = pre(cache.batch(rows))
        encoder = policy.model.encoder
        with torch.no_grad():
            _, lit = encoder(batch[IMAGE_KEY], batch[EVENT_FRAME_KEY], fusion_energy=True)
            _, dark = encoder(batch[DARK_IMAGE_KEY], batch[DARK_EVENTS_KEY], fusion_energy=True)
        print(f"{path.rstrip('/').split('/')[-1]:<40} {float(lit.mean()):>8.4f} {float(dark.mean()):>8.4f}")


if __name__ == "__main__":
    main()
