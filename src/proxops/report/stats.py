"""Statistics the report draws on: score intervals, paired bootstrap intervals, Pareto fronts, axis limits.

Pure numpy functions over arrays; nothing here reads files or plots.
"""

from __future__ import annotations

import numpy as np

Z95 = 1.959963984540054
"""The standard normal 97.5 % quantile: two-sided 95 % intervals."""

BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20150601
"""Seed of the paired-difference bootstrap, so a report rebuilt from the same trials is identical."""


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval for a binomial proportion k/n (Wilson 1927; Agresti & Coull 1998, eq. 2).

    Unlike the normal ("Wald") interval it stays inside [0, 1] and is not empty at
    k = 0 or k = n. Returns None for n = 0.
    """
    if n <= 0:
        return None
    if not 0 <= k <= n:
        raise ValueError(f"k = {k} successes out of n = {n} trials")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    # at k = 0 (k = n) the bound is exactly 0 (1); rounding must not move it past the estimate
    lo = 0.0 if k == 0 else min(p, max(0.0, centre - half))
    hi = 1.0 if k == n else max(p, min(1.0, centre + half))
    return float(lo), float(hi)


def bootstrap_mean_interval(diffs: np.ndarray, rng: np.random.Generator, n_resamples: int = BOOTSTRAP_RESAMPLES,
                            level: float = 0.95) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of `diffs` (shape (n,)); None when n < 2.

    Resamples in blocks so memory stays near 8 MB whatever n is.
    """
    diffs = np.asarray(diffs, dtype=np.float64)
    if diffs.ndim != 1:
        raise ValueError(f"diffs must be one-dimensional, got shape {diffs.shape}")
    n = diffs.size
    if n < 2:
        return None
    means = np.empty(n_resamples)
    block = max(1, 1_000_000 // n)
    for start in range(0, n_resamples, block):
        stop = min(n_resamples, start + block)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = diffs[idx].mean(axis=1)
    tail = (1 - level) / 2 * 100
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)


def pareto_front(cost_a: np.ndarray, cost_b: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both costs (both minimised), sorted by `cost_a`.

    Shapes (n,) each. Ties in `cost_a` keep only the point with the smallest `cost_b`.
    """
    a = np.asarray(cost_a, dtype=np.float64)
    b = np.asarray(cost_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"costs must be matching one-dimensional arrays, got {a.shape} and {b.shape}")
    ok = np.flatnonzero(np.isfinite(a) & np.isfinite(b))
    order = ok[np.lexsort((b[ok], a[ok]))]
    front = []
    best_b = np.inf
    for i in order:
        if b[i] < best_b:
            front.append(i)
            best_b = b[i]
    return np.array(front, dtype=np.int64)


def min_span_limits(values: np.ndarray, floor: float, fraction: float = 0.25, nonnegative: bool = False,
                    margin: float = 0.05) -> tuple[float, float] | None:
    """Axis limits around `values` that span at least max(`floor`, `fraction` x the largest |value|).

    So a quantity that is constant to within numerical ripple (a 1e-3 cm/s wobble on
    a 2.5 cm/s approach) is drawn as the flat line it is, instead of filling the axis.
    A `nonnegative` quantity (a speed, a fuel) never gets a negative lower limit unless
    the data go below zero. None when no value is finite.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo
    need = max(floor, fraction * float(np.abs(v).max()))
    if span < need:
        mid = (lo + hi) / 2
        lo, hi = mid - need / 2, mid + need / 2
    else:
        lo, hi = lo - margin * span, hi + margin * span
    if nonnegative and lo < 0 <= v.min():
        lo, hi = 0.0, hi - lo
    return lo, hi


def quantile_bins(values: np.ndarray, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Equal-count bins of `values` (shape (n,), finite): (edges (k + 1,), bin index of each value (n,)).

    The edges are the values' quantiles, so each bin holds about n / `n_bins` values; repeated
    quantiles (a value drawn many times) merge their bins, so k <= `n_bins`. Bin i holds
    edges[i] <= v < edges[i + 1], the last one also its upper edge.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or not np.isfinite(v).all():
        raise ValueError("values must be a one-dimensional array of finite numbers")
    if n_bins < 1:
        raise ValueError(f"n_bins must be at least 1, got {n_bins}")
    edges = np.unique(np.quantile(v, np.linspace(0.0, 1.0, n_bins + 1)))
    if edges.size < 2:  # a constant: one bin
        edges = np.array([edges[0], edges[0]])
    index = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, edges.size - 2)
    return edges, index
