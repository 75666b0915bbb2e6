"""Row-wise kernels on (n_trials, 3) arrays, written as elementwise column arithmetic.

Two reasons: numpy's reductions along a length-3 last axis are several times slower
than column sums at the batch sizes used here, and BLAS products (``a @ M``) may
round differently for different batch sizes. Elementwise arithmetic gives every
trial bit-identical results whatever batch it is in (batched equals single-trial).
"""

import numpy as np

from proxops._jit import compiled, select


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


def _cw6_numpy(r: np.ndarray, v: np.ndarray, phi_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``[r v] @ phi_t`` for a (6, 6) transposed transition: the plain numpy path."""
    r_new = rowmap(r, phi_t[:3, :3]) + rowmap(v, phi_t[3:, :3])
    v_new = rowmap(r, phi_t[:3, 3:]) + rowmap(v, phi_t[3:, 3:])
    return r_new, v_new


def _make_cw6_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(r, v, p, r_new, v_new):  # pragma: no cover - compiled
        for i in range(r.shape[0]):
            r0, r1, r2, v0, v1, v2 = r[i, 0], r[i, 1], r[i, 2], v[i, 0], v[i, 1], v[i, 2]
            for k in range(3):
                # the same operation order as the numpy path, so both give identical bits
                r_new[i, k] = (r0 * p[0, k] + r1 * p[1, k] + r2 * p[2, k]) + (v0 * p[3, k] + v1 * p[4, k] + v2 * p[5, k])
                v_new[i, k] = (r0 * p[0, k + 3] + r1 * p[1, k + 3] + r2 * p[2, k + 3]) + (
                    v0 * p[3, k + 3] + v1 * p[4, k + 3] + v2 * p[5, k + 3]
                )

    def cw6(r, v, phi_t):
        r = np.ascontiguousarray(r, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        r_new, v_new = np.empty_like(r), np.empty_like(v)
        kernel(r, v, phi_t, r_new, v_new)
        return r_new, v_new

    return cw6


cw6 = select(_cw6_numpy, _make_cw6_numba)
"""``(r_new, v_new)`` = rows of ``[r v] @ phi_t``: the CW step of a batch, (n, 3) each.

numba-compiled (cached) when available: ten small numpy temporaries per step were the
largest cost of the `physical` profile (BENCHMARKS.md); set PROXOPS_NUMBA=0 for the
plain numpy path, which the tests compare against bit for bit."""


def _pow_exp_numpy(base: float, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return base**x, np.exp(-g)


def _make_pow_exp_numba():
    kernel = compiled("pow_exp")

    def pow_exp(base, x, g):
        p, e = np.empty_like(x), np.empty_like(g)
        kernel(float(base), np.ascontiguousarray(x, np.float64), np.ascontiguousarray(g, np.float64), p, e)
        return p, e

    return pow_exp


pow_exp = select(_pow_exp_numpy, _make_pow_exp_numba, same_bits=False, aot=True)
"""``(base ** x, exp(-g))`` elementwise for (n,) arrays: the reactive controller's weights.

Compiled, these are the C library's pow and exp, as the fused reactive loop (`proxops._fused`)
computes them, at every batch size wherever numba runs; numpy's own vectorised routines
(``PROXOPS_NUMBA=0``) differ from them by at most 1 ulp on a few per cent of arguments
(`tests/test_kernels.py`)."""
