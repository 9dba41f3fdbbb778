"""Numba kernels behind the hot event representations (pure: inputs are never modified)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def normalised_count_rgb(x, y, height, width, out):
    """Per-pixel event count, min-max normalised to [0, 1], written to all three channels of
    ``out`` ((H, W, 3) float32): the paper's Eq. 3 without demosaicing, in one pass."""
    counts = np.zeros(height * width, np.int32)
    for i in range(x.size):
        counts[np.int64(y[i]) * width + np.int64(x[i])] += 1
    lo = counts[0]
    hi = counts[0]
    for i in range(counts.size):
        c = counts[i]
        if c < lo:
            lo = c
        elif c > hi:
            hi = c
    flat = out.ravel()
    scale = np.float32(1.0 / (hi - lo)) if hi > lo else np.float32(0.0)
    for i in range(counts.size):
        v = np.float32(counts[i] - lo) * scale
        flat[3 * i] = v
        flat[3 * i + 1] = v
        flat[3 * i + 2] = v
