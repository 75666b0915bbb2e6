"""Row-wise kernels on (n_trials, 3) arrays, written as elementwise column arithmetic.

Two reasons: numpy's reductions along a length-3 last axis are several times slower
than column sums at the batch sizes used here, and BLAS products (``a @ M``) may
round differently for different batch sizes. Elementwise arithmetic gives every
trial bit-identical results whatever batch it is in (batched equals single-trial).
"""

import numpy as np


def l1(a: np.ndarray) -> np.ndarray:
    """Per-row L1 norm of an (n, 3) array."""
    b = np.abs(a)
    return b[:, 0] + b[:, 1] + b[:, 2]


def l2(a: np.ndarray) -> np.ndarray:
    """Per-row Euclidean norm of an (n, 3) array."""
    b = a * a
    return np.sqrt(b[:, 0] + b[:, 1] + b[:, 2])


def rowmap(a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``a @ m`` for a (n, 3) batch and a (3, k) matrix, deterministic per row."""
    return a[:, 0:1] * m[0] + a[:, 1:2] * m[1] + a[:, 2:3] * m[2]
