"""Addressable, counter-based random numbers: one stream per trial and subsystem.

Each trial's randomness comes from ``SeedSequence([study_seed, trial_id])``; that
sequence yields one 64-bit key per subsystem (sensor, thruster, ...). A draw is
a pure function of (key, step, draw index), computed with the SplitMix64
finaliser, so the numbers a trial sees do not depend on which other trials share
its batch, on chunk sizes, worker counts or order. This is why a batched run
equals the same trials run one at a time, and why any trial can be re-run alone.

Hand-written (rather than numpy Generators) because a Generator per trial would
need a Python loop over trials at every step. The draws are numba-compiled when
numba is present (set PROXOPS_NUMBA=0 for the numpy path); both give the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import once, select

SUBSYSTEMS = ("sensor", "thruster", "dispersion", "imu")
"""Subsystem names, in the order their keys are drawn from a trial's SeedSequence."""

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(s) for s in (30, 27, 31, 11))
_TWO_M53 = 2.0**-53


def _splitmix64(z: np.ndarray) -> np.ndarray:
    """SplitMix64 output function of an unsigned 64-bit array (wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def trial_keys(seed: int, trial_ids: np.ndarray) -> dict[str, np.ndarray]:
    """Per-subsystem 64-bit keys for each trial.

    Parameters
    ----------
    seed : int
        The study seed (non-negative).
    trial_ids : (n_trials,) int array
        Global trial identities.

    Returns
    -------
    dict name -> (n_trials,) uint64, one entry per name in `SUBSYSTEMS`.
    """
    trial_ids = np.asarray(trial_ids, dtype=np.int64)
    if trial_ids.ndim != 1:
        raise ValueError(f"trial_ids must be 1-D, got shape {trial_ids.shape}")
    words = np.empty((trial_ids.size, len(SUBSYSTEMS)), dtype=np.uint64)
    for i, tid in enumerate(trial_ids.tolist()):
        words[i] = np.random.SeedSequence([int(seed), int(tid)]).generate_state(len(SUBSYSTEMS), np.uint64)
    return {name: words[:, j].copy() for j, name in enumerate(SUBSYSTEMS)}


def _uniform_numpy(keys: np.ndarray, steps: np.ndarray, k: int, max_draws: int) -> np.ndarray:
    counter = steps.astype(np.uint64)[:, None] * np.uint64(max_draws) + np.arange(1, k + 1, dtype=np.uint64)[None, :]
    z = keys[:, None] + counter * _GOLDEN
    return (_splitmix64(z) >> _S11).astype(np.float64) * _TWO_M53


@once
def _make_uniform_numba():
    import numba

    @numba.njit(cache=True, nogil=True)
    def kernel(keys, steps, k, max_draws, out):  # pragma: no cover - compiled
        for i in range(keys.shape[0]):
            base = np.uint64(steps[i]) * np.uint64(max_draws)
            for j in range(k):
                z = keys[i] + (base + np.uint64(j + 1)) * np.uint64(0x9E3779B97F4A7C15)
                z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
                z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
                z = z ^ (z >> np.uint64(31))
                out[i, j] = np.float64(z >> np.uint64(11)) * 1.1102230246251565e-16  # 2**-53

    @numba.njit(cache=True, nogil=True)
    def symmetric_kernel(keys, steps, k, offset, max_draws, out):  # pragma: no cover - compiled
        for i in range(keys.shape[0]):
            base = np.uint64(steps[i]) * np.uint64(max_draws)
            for j in range(k):
                z = keys[i] + (base + np.uint64(offset + j + 1)) * np.uint64(0x9E3779B97F4A7C15)
                z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
                z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
                z = z ^ (z >> np.uint64(31))
                out[i, j] = 2.0 * (np.float64(z >> np.uint64(11)) * 1.1102230246251565e-16) - 1.0

    def uniform(keys, steps, k, max_draws):
        out = np.empty((keys.shape[0], k))
        kernel(np.ascontiguousarray(keys), np.ascontiguousarray(steps), int(k), int(max_draws), out)
        return out

    def symmetric(keys, steps, k, offset, max_draws):
        out = np.empty((keys.shape[0], k))
        symmetric_kernel(np.ascontiguousarray(keys), np.ascontiguousarray(steps), int(k), int(offset), int(max_draws), out)
        return out

    return uniform, symmetric


def _symmetric_numpy(keys, steps, k, offset, max_draws):
    return 2.0 * _uniform_numpy(keys, steps, k + offset, max_draws)[:, offset:] - 1.0


_uniform = select(_uniform_numpy, lambda: _make_uniform_numba()[0])
_symmetric = select(_symmetric_numpy, lambda: _make_uniform_numba()[1])


@dataclass(frozen=True)
class Stream:
    """The random stream of one subsystem for a batch of trials.

    ``uniform(step, k)`` gives draws in [0, 1) of shape (n_trials, k) that depend
    only on each trial's key, the integer step and the draw index 0..k-1 (at most
    `max_draws` per step). `step` is one integer for the whole batch or one per
    trial (an (n_trials,) array: trials of a vector environment are at different steps).
    """

    keys: np.ndarray  # (n_trials,) uint64
    max_draws: int = 16

    def _steps(self, step, k: int) -> np.ndarray:
        if k > self.max_draws:
            raise ValueError(f"at most {self.max_draws} draws per step, asked for {k}")
        if isinstance(step, np.ndarray) and step.dtype == np.int64 and step.shape == self.keys.shape:
            return step  # the engine's per-trial steps (never negative)
        steps = np.broadcast_to(np.asarray(step, dtype=np.int64), self.keys.shape)
        if steps.size and steps.min() < 0:
            raise ValueError("steps must be non-negative")
        return steps

    def uniform(self, step, k: int) -> np.ndarray:
        return _uniform(self.keys, self._steps(step, k), k, self.max_draws)

    def symmetric(self, step, k: int, offset: int = 0) -> np.ndarray:
        """Draws from U(-1, 1), shape (n_trials, k); `offset` skips the first draws of the step."""
        return _symmetric(self.keys, self._steps(step, k + offset), k, offset, self.max_draws)

    def normal(self, step, k: int) -> np.ndarray:
        """Standard normal draws, shape (n_trials, k), by the Box-Muller transform of 2k uniforms of the step."""
        u = self.uniform(step, 2 * k)
        radius = np.sqrt(-2.0 * np.log(1.0 - u[:, :k]))  # 1 - u lies in (0, 1]
        return radius * np.cos(2.0 * np.pi * u[:, k:])

    def take(self, index: np.ndarray) -> Stream:
        """The stream restricted to a subset of trials (index or boolean mask)."""
        return Stream(self.keys[index], self.max_draws)
