"""The learning rate over a training run, as a function of the step alone (so a resumed run
follows the same schedule). Imports nothing heavy, so ``evla-train --help`` and its argument
errors answer at once."""

from __future__ import annotations

import math

LR_SCHEDULES = ("cosine", "constant")
WARMUP_STEPS = 100
"""Linear learning-rate warm-up at the start of the cosine schedule (steps)."""
FINAL_LR_FRACTION = 0.1
"""The cosine schedule ends at this fraction of the base learning rate."""


def learning_rate(step: int, steps: int, base_lr: float, schedule: str = "cosine") -> float:
    """The learning rate of 0-based step ``step`` of ``steps``: ``"constant"``: ``base_lr``;
    ``"cosine"``: a linear warm-up over :data:`WARMUP_STEPS`, then a half cosine from ``base_lr``
    down to ``FINAL_LR_FRACTION * base_lr`` at the last step (Loshchilov & Hutter, "SGDR:
    Stochastic Gradient Descent with Warm Restarts", ICLR 2017, without restarts). A function of
    the step alone, so a resumed run follows the same schedule."""
    if schedule == "constant":
        return base_lr
    warmup = min(WARMUP_STEPS, max(1, steps // 10))
    if step < warmup:
        return base_lr * (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, steps - 1 - warmup))
    return base_lr * (FINAL_LR_FRACTION + (1 - FINAL_LR_FRACTION) * 0.5 * (1 + math.cos(math.pi * progress)))
