"""Addressable, counter-based random numbers: one stream per trial and subsystem.

Each trial's randomness comes from ``SeedSequence([study_seed, trial_id])`` (numpy's
algorithm, computed for a whole batch at once); that
sequence yields one 64-bit key per subsystem (sensor, thruster, ...). A draw is
a pure function of (key, step, draw index), computed with the SplitMix64
finaliser, so the numbers a trial sees do not depend on which other trials share
its batch, on chunk sizes, worker counts or order. This is why a batched run
equals the same trials run one at a time, and why any trial can be re-run alone.

Hand-written (rather than numpy Generators) because a Generator per trial would
need a Python loop over trials at every step. One definition (`proxops.models.draws`),
numba-compiled when numba runs, applied to whole arrays where it does not; both give
the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops._jit import compiled, select
from proxops.models import draws

SUBSYSTEMS = ("sensor", "thruster", "dispersion", "imu")
"""Subsystem names, in the order their keys are drawn from a trial's SeedSequence."""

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
    dict name -> (n_trials,) uint64, one entry per name in `SUBSYSTEMS`: the words of
    ``SeedSequence([seed, trial_id]).generate_state(len(SUBSYSTEMS), np.uint64)``, computed for
    all trials at once (`_seed_sequence_words`; tested against numpy's SeedSequence).
    """
    trial_ids = np.asarray(trial_ids, dtype=np.int64)
    if trial_ids.ndim != 1:
        raise ValueError(f"trial_ids must be 1-D, got shape {trial_ids.shape}")
    if (trial_ids < 0).any() or int(seed) < 0:
        raise ValueError("seed and trial ids must be non-negative")
    words = _seed_sequence_words(int(seed), trial_ids, len(SUBSYSTEMS))
    return {name: words[:, j].copy() for j, name in enumerate(SUBSYSTEMS)}


_U32 = np.uint32
_INIT_A, _MULT_A, _INIT_B, _MULT_B = _U32(0x43B0D7E5), _U32(0x931E8875), _U32(0x8B51F9DD), _U32(0x58F38DED)
_MIX_L, _MIX_R, _XSHIFT = _U32(0xCA01F9DD), _U32(0x4973F715), _U32(16)


def _seed_sequence_words(seed: int, ids: np.ndarray, n_words: int) -> np.ndarray:
    """``SeedSequence([seed, id]).generate_state(n_words, np.uint64)`` for every id, (n, n_words) uint64.

    numpy's algorithm (entropy as 32-bit words, a pool of four mixed with its hash
    functions, output words hashed from the pool), written on arrays of trials: one
    SeedSequence per trial in a Python loop cost 20 us a trial, a tenth of a second per
    5,000 trials at every start-up.
    """
    n = ids.size
    out = np.empty((n, n_words), np.uint64)
    seed_words = [seed & 0xFFFFFFFF] + ([seed >> 32] if seed >= 2**32 else [])
    wide = ids >= 2**32  # ids of two 32-bit words
    with np.errstate(over="ignore"):
        for two in (False, True):
            sel = np.flatnonzero(wide == two)
            if not sel.size:
                continue
            u = ids[sel].astype(np.uint64)
            entropy = [np.full(sel.size, w, _U32) for w in seed_words] + [(u & np.uint64(0xFFFFFFFF)).astype(_U32)]
            if two:
                entropy.append((u >> np.uint64(32)).astype(_U32))
            h = [_INIT_A]

            def hashmix(value, h=h):
                value = value ^ h[0]
                h[0] = h[0] * _MULT_A
                value = value * h[0]
                return value ^ (value >> _XSHIFT)

            def mix(x, y):
                r = _MIX_L * x - _MIX_R * y
                return r ^ (r >> _XSHIFT)

            pool = [hashmix(entropy[i] if i < len(entropy) else np.zeros(sel.size, _U32)) for i in range(4)]
            for i_src in range(4):
                for i_dst in range(4):
                    if i_src != i_dst:
                        pool[i_dst] = mix(pool[i_dst], hashmix(pool[i_src]))
            for i_src in range(4, len(entropy)):
                for i_dst in range(4):
                    pool[i_dst] = mix(pool[i_dst], hashmix(entropy[i_src]))
            hb = _INIT_B
            state = []
            for i in range(2 * n_words):
                d = pool[i % 4] ^ hb
                hb = hb * _MULT_B
                d = d * hb
                state.append(d ^ (d >> _XSHIFT))
            for w in range(n_words):  # little-endian pairs of 32-bit words
                out[sel, w] = state[2 * w].astype(np.uint64) | (state[2 * w + 1].astype(np.uint64) << np.uint64(32))
    return out


def _uniform_plain(keys: np.ndarray, steps: np.ndarray, k: int, max_draws: int) -> np.ndarray:
    """`proxops.models.draws.unit` of a whole batch at once (the plain route: no branch, so arrays broadcast)."""
    return draws.unit(keys[:, None], draws.counter(steps[:, None], np.arange(k)[None, :], max_draws))


def _symmetric_plain(keys, steps, k, offset, max_draws):
    return 2.0 * _uniform_plain(keys, steps, k + offset, max_draws)[:, offset:] - 1.0


def _make_uniform_numba():
    kernel = compiled("uniform")

    def uniform(keys, steps, k, max_draws):
        out = np.empty((keys.shape[0], k))
        kernel(np.ascontiguousarray(keys), np.ascontiguousarray(steps), int(k), int(max_draws), out)
        return out

    return uniform


def _make_symmetric_numba():
    kernel = compiled("symmetric")

    def symmetric(keys, steps, k, offset, max_draws):
        out = np.empty((keys.shape[0], k))
        kernel(np.ascontiguousarray(keys), np.ascontiguousarray(steps), int(k), int(offset), int(max_draws), out)
        return out

    return symmetric


_uniform = select(_uniform_plain, _make_uniform_numba, aot=True)
_symmetric = select(_symmetric_plain, _make_symmetric_numba, aot=True)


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

    def steps(self, step, k: int) -> np.ndarray:
        """`step` as one non-negative int64 per trial, checked for `k` draws."""
        if k > self.max_draws:
            raise ValueError(f"at most {self.max_draws} draws per step, asked for {k}")
        if isinstance(step, np.ndarray) and step.dtype == np.int64 and step.shape == self.keys.shape:
            return step  # the engine's per-trial steps (never negative)
        steps = np.broadcast_to(np.asarray(step, dtype=np.int64), self.keys.shape)
        if steps.size and steps.min() < 0:
            raise ValueError("steps must be non-negative")
        return steps

    def uniform(self, step, k: int) -> np.ndarray:
        return _uniform(self.keys, self.steps(step, k), k, self.max_draws)

    def symmetric(self, step, k: int, offset: int = 0) -> np.ndarray:
        """Draws from U(-1, 1), shape (n_trials, k); `offset` skips the first draws of the step."""
        return _symmetric(self.keys, self.steps(step, k + offset), k, offset, self.max_draws)

    def normal(self, step, k: int) -> np.ndarray:
        """Standard normal draws, shape (n_trials, k), by the Box-Muller transform of 2k uniforms of the step."""
        u = self.uniform(step, 2 * k)
        radius = np.sqrt(-2.0 * np.log(1.0 - u[:, :k]))  # 1 - u lies in (0, 1]
        return radius * np.cos(2.0 * np.pi * u[:, k:])

    def take(self, index: np.ndarray) -> Stream:
        """The stream restricted to a subset of trials (index or boolean mask)."""
        return Stream(self.keys[index], self.max_draws)
