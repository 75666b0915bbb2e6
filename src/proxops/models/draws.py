"""Counter-based random draws: a trial's draw is a pure function of its key, the step and the draw's index.

The SplitMix64 output function of ``key + counter * golden`` (wrapping unsigned 64-bit arithmetic),
as `proxops.rng` documents. Every function here also takes whole arrays of keys and counters (numpy
broadcasting, no branch), which is how the plain-Python route draws a batch at once.
"""

import numpy as np

KERNELS = ("unit", "counter", "symmetric")
"""The functions compiled code may call (`proxops.models.register`)."""

MAX_DRAWS = 16
"""Draws per step and trial (`proxops.rng.Stream.max_draws`, the engine's streams)."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_M53 = 1.1102230246251565e-16  # 2**-53


def unit(key, count):
    """Draw `count` (uint64, from 1) of the stream `key` (uint64): U[0, 1) on the 2**-53 grid."""
    z = key + count * _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    z = z ^ (z >> _S31)
    return (z >> _S11) * _TWO_M53  # the 53 bits exactly as a float64


def counter(step, j, max_draws):
    """The counter of draw `j` (0-based) of `step`, with `max_draws` draws per step."""
    return np.uint64(step) * np.uint64(max_draws) + np.uint64(j + 1)


def symmetric(key, step, j):
    """Draw `j` of `step` of an engine stream, U(-1, 1) (`MAX_DRAWS` draws per step)."""
    return 2.0 * unit(key, counter(step, j, MAX_DRAWS)) - 1.0
