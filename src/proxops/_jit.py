"""Choosing between a numba kernel and its plain numpy path.

Every kernel proxops compiles has a numpy twin giving the same bits (tests compare
them). The kernel is used when numba imports and ``PROXOPS_NUMBA`` is not "0".
"""

from __future__ import annotations

import os


def select(numpy_impl, make_numba_impl):
    """`make_numba_impl()` (which imports numba and builds the kernel) or `numpy_impl`."""
    if os.environ.get("PROXOPS_NUMBA", "1") == "0":
        return numpy_impl
    try:
        return make_numba_impl()
    except ImportError:  # numba missing: the numpy path gives the same results, slower
        return numpy_impl
