"""Honest small-sample statistics for benchmark tables and the regression gate: confidence
intervals, and exact (or fixed-seed Monte-Carlo) permutation tests."""

from __future__ import annotations

import itertools
import math

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success proportion (0..1); (0, 1) for n = 0."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def bootstrap_mean_interval(values, n_resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean (fixed seed: the same table every run)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    means = rng.choice(values, size=(n_resamples, values.size), replace=True).mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


EXACT_MAX_NONZERO = 16
"""The paired test enumerates all 2^m sign patterns exactly up to this many non-zero differences."""
EXACT_MAX_SPLITS = 2**16
"""The unpaired test enumerates all splits exactly up to this many."""
MONTE_CARLO_RESAMPLES = 20_000
MONTE_CARLO_SEED = 0
_TOL = 1e-9  # scores are in [0, 1]: statistics closer than this are ties


def sign_flip_test(
    differences,
    exact_max: int = EXACT_MAX_NONZERO,
    n_resamples: int = MONTE_CARLO_RESAMPLES,
    seed: int = MONTE_CARLO_SEED,
) -> tuple[float, str]:
    """Two-sided sign-flip permutation test of the mean of paired differences (H0: symmetric
    about 0). Returns (p, "exact" or "Monte-Carlo"). Zero differences flip to themselves and are
    dropped; none left gives p = 1."""
    d = np.asarray(differences, dtype=float)
    d = d[np.abs(d) > _TOL]
    m = d.size
    if m == 0:
        return 1.0, "exact"
    observed = abs(d.sum()) - _TOL
    if m <= exact_max:
        patterns = np.arange(2**m)[:, None] >> np.arange(m) & 1  # every sign pattern once
        sums = np.abs((1 - 2 * patterns) @ d)
        return float(np.count_nonzero(sums >= observed) / 2**m), "exact"
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n_resamples, 2000):
        signs = rng.choice(np.array([-1.0, 1.0]), size=(min(2000, n_resamples - start), m))
        hits += int(np.count_nonzero(np.abs(signs @ d) >= observed))
    return (hits + 1) / (n_resamples + 1), "Monte-Carlo"


def permutation_test(
    new,
    baseline,
    exact_max: int = EXACT_MAX_SPLITS,
    n_resamples: int = MONTE_CARLO_RESAMPLES,
    seed: int = MONTE_CARLO_SEED,
) -> tuple[float, str]:
    """Two-sided permutation test of mean(new) - mean(baseline) for unpaired samples. Returns
    (p, "exact" or "Monte-Carlo")."""
    a, b = np.asarray(new, dtype=float), np.asarray(baseline, dtype=float)
    n1, n2 = a.size, b.size
    if n1 == 0 or n2 == 0:
        raise ValueError("permutation_test needs at least one value on each side")
    pooled = np.concatenate([a, b])
    total = pooled.sum()
    observed = abs(a.mean() - b.mean()) - _TOL

    def stats(sum_new):
        return np.abs(sum_new / n1 - (total - sum_new) / n2)

    splits = math.comb(n1 + n2, n1)
    if splits <= exact_max:
        chosen = np.fromiter(
            itertools.chain.from_iterable(itertools.combinations(range(n1 + n2), n1)), dtype=np.intp
        ).reshape(splits, n1)
        return float(np.count_nonzero(stats(pooled[chosen].sum(axis=1)) >= observed) / splits), "exact"
    rng = np.random.default_rng(seed)
    hits = 0
    for start in range(0, n_resamples, 2000):
        rows = min(2000, n_resamples - start)
        order = rng.permuted(np.tile(np.arange(n1 + n2), (rows, 1)), axis=1)
        hits += int(np.count_nonzero(stats(pooled[order[:, :n1]].sum(axis=1)) >= observed))
    return (hits + 1) / (n_resamples + 1), "Monte-Carlo"
