"""The forward precisions of ``evla-train``. Imports nothing heavy, so ``evla-train --help``
and its argument errors answer at once."""

from __future__ import annotations

PRECISIONS = ("float32", "bfloat16")
"""``float32`` throughout, or the forward under ``torch.autocast(dtype=torch.bfloat16)``: matrix
products and convolutions in bfloat16 (PyTorch's autocast op lists), the weights, gradients and
AdamW's state in float32. bfloat16 pays only on CPUs with bfloat16 instructions (AVX-512 BF16,
AMX) and on GPUs; elsewhere it is many times slower (``benchmarks/train_speed.py``)."""
