"""Global sensitivity of a dispersed study's outcomes to what it draws per trial: SALib's RBD-FAST on the trials as run.

A dispersed study draws each trial's initial state (a sampler) and model parameters (``[dispersions]``)
and records them with its outcome, so the sensitivity analysis needs no extra runs: it is computed from
the given samples. RBD-FAST (random balance design Fourier amplitude sensitivity test; Tarantola, Gatelli
and Mara 2006, with Plischke's 2010 reordering and Tissot and Prieur's 2012 bias correction) estimates each
input's first-order index S1, the share of the output's variance its value alone explains, from any
sample of independent inputs: the uniform, normal, Latin-hypercube and Sobol designs of `proxops.study`
alike. Sobol' total indices would need Saltelli's cross-sampled design, which a study does not run.
"""

from __future__ import annotations

import numpy as np

SENSITIVITY_MIN_SAMPLES = 64
"""Fewer trials than this (per cell and metric) get no indices: RBD-FAST's estimate is then mostly noise."""
SENSITIVITY_MAX_SAMPLES = 5_000
"""At most this many trials per cell and metric (a fixed-seed sample), so a large study's report stays quick."""
HARMONICS = 10
"""RBD-FAST's interference parameter M: the harmonics summed per input (SALib's default)."""
BOOTSTRAP_RESAMPLES = 50
"""Bootstrap resamples of each index's interval (SALib's are half-size subsamples): enough for its half-width, and
half the cost of SALib's default 100."""
SEED = 20260601
"""Seed of the subsample and of SALib's bootstrap, so a report rebuilt from the same trials is identical."""
METHOD = "RBD-FAST first-order indices (SALib)"


def first_order_indices(inputs: np.ndarray, output: np.ndarray, names: list[str]) -> dict:
    """RBD-FAST first-order indices of `output` (shape (n,)) to each column of `inputs` (shape (n, d)).

    Returns ``{"n", "S1": {name: value}, "S1_conf": {name: half-width of the 95 % bootstrap interval}}``,
    or ``{"n", "note"}`` where the indices cannot be estimated (too few samples, or an output or input
    that does not vary). Non-finite rows are dropped first.
    """
    x = np.asarray(inputs, dtype=np.float64)
    y = np.asarray(output, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],) or x.shape[1] != len(names):
        raise ValueError(f"inputs (n, {len(names)}) and output (n,) expected, got {x.shape} and {y.shape}")
    ok = np.isfinite(y) & np.isfinite(x).all(axis=1)
    x, y = x[ok], y[ok]
    n = int(y.size)
    if n < SENSITIVITY_MIN_SAMPLES:
        return {"n": n, "note": f"{n} trials: at least {SENSITIVITY_MIN_SAMPLES} are needed"}
    if np.ptp(y) == 0:
        return {"n": n, "note": "the metric does not vary over these trials"}
    rng = np.random.default_rng(SEED)
    if n > SENSITIVITY_MAX_SAMPLES:
        keep = np.sort(rng.choice(n, SENSITIVITY_MAX_SAMPLES, replace=False))
        x, y = x[keep], y[keep]
    from SALib.analyze import rbd_fast  # imports pandas: only when a report has something to analyse

    problem = {"num_vars": len(names), "names": list(names), "bounds": [[float(a), float(b)] for a, b in zip(x.min(0), x.max(0))]}
    res = rbd_fast.analyze(problem, x, y, M=HARMONICS, num_resamples=BOOTSTRAP_RESAMPLES, conf_level=0.95, seed=rng)
    out = {"n": n, "S1": {}, "S1_conf": {}}
    for name, s1, conf in zip(names, res["S1"], res["S1_conf"]):
        out["S1"][name] = _finite(s1)
        out["S1_conf"][name] = _finite(conf)
    return out


def _finite(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None
