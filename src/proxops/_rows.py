"""Row-wise kernels on (n_trials, 3) arrays, written as elementwise column arithmetic.

Two reasons: numpy's reductions along a length-3 last axis are several times slower
than column sums at the batch sizes used here, and BLAS products (``a @ M``) may
round differently for different batch sizes. Elementwise arithmetic gives every
trial bit-identical results whatever batch it is in (batched equals single-trial).
"""

import numpy as np

from proxops._jit import compiled, select
from proxops.models import cw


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


COLUMNS_FROM = 16
"""On the plain route, the batch size from which the CW step runs on whole columns (below, trial by trial: a few
trials' scalar arithmetic costs less than numpy's per-call overhead of the column form)."""


def _cw6_plain(r: np.ndarray, v: np.ndarray, phi_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`proxops.models.cw.propagate` of the batch: of whole columns at once (no branch, so arrays broadcast), or of
    each trial's floats for a small batch; the same IEEE arithmetic, so the same bits."""
    if r.shape[0] < COLUMNS_FROM:
        out = np.array([cw.propagate(phi_t, False, *row) for row in np.hstack((r, v)).tolist()]).reshape(-1, 6)
        return np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])
    n0, n1, n2, u0, u1, u2 = cw.propagate(phi_t, False, r[:, 0], r[:, 1], r[:, 2], v[:, 0], v[:, 1], v[:, 2])
    return np.column_stack((n0, n1, n2)), np.column_stack((u0, u1, u2))


def _make_cw6_numba():
    kernel = compiled("cw_step")

    def cw6(r, v, phi_t):
        r = np.ascontiguousarray(r, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        r_new, v_new = np.empty_like(r), np.empty_like(v)
        kernel(r, v, phi_t, r_new, v_new)
        return r_new, v_new

    return cw6


cw6 = select(_cw6_plain, _make_cw6_numba, aot=True)
"""``(r_new, v_new)`` = rows of ``[r v] @ phi_t``: the CW step of a batch, (n, 3) each (`proxops.models.cw`).

numba-compiled (cached) when available: ten small numpy temporaries per step were the
largest cost of the `physical` profile (BENCHMARKS.md); the plain route applies the same
function to whole columns, with the same bits."""
