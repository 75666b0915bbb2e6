"""Position estimators: the paper's per-axis random-walk Kalman filter, and pass-through."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from proxops.units import IN_M


@dataclass(frozen=True)
class RandomWalkKalman:
    """Per-axis scalar Kalman filter with a random-walk process model (paper section V-D).

    Each axis: predict ``P += Q``; update ``K = P / (P + R)``,
    ``x += K (z - x)``, ``P = (1 - K) P``. Initialised on the first valid
    measurement (x = z, P = P0). A due trial without a valid measurement (a
    dropout) predicts only. Defaults are the paper's values in in^2, in SI.
    """

    q_m2: float = 0.032 * IN_M**2
    r_m2: float = 1.0 * IN_M**2
    p0_m2: float = 1.0 * IN_M**2
    name: str = "kalman"

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        return {
            "x_m": np.full((n_trials, 3), np.nan),
            "p_m2": np.full((n_trials, 3), np.nan),
            "started": np.zeros(n_trials, bool),
        }

    def update(self, mem: dict, z_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """One filter call for the given trials; updates `mem` in place, returns the estimate (n, 3).

        The first valid measurement becomes the prior (x = z, P = P0) and is then
        processed like every later one; this reading reproduces the paper's
        filtered rows (Tables II-III) better than skipping that first update.
        """
        first = (valid & ~mem["started"])[:, None]
        started = mem["started"] | valid
        x = np.where(first, z_m, mem["x_m"])
        p = np.where(first, self.p0_m2, mem["p_m2"])
        p = np.where(started[:, None], p + self.q_m2, p)  # predict (random walk)
        upd = (started & valid)[:, None]
        k = p / (p + self.r_m2)
        x = np.where(upd, x + k * (np.where(upd, z_m, 0.0) - x), x)
        p = np.where(upd, (1.0 - k) * p, p)
        mem["x_m"], mem["p_m2"], mem["started"] = x, p, started
        return x


@dataclass(frozen=True)
class PassThrough:
    """No filter: the estimate is the latest valid measurement (held through dropouts)."""

    name: str = "none"

    def init_memory(self, n_trials: int) -> dict[str, np.ndarray]:
        return {"x_m": np.full((n_trials, 3), np.nan), "started": np.zeros(n_trials, bool)}

    def update(self, mem: dict, z_m: np.ndarray, valid: np.ndarray) -> np.ndarray:
        x = np.where(valid[:, None], z_m, mem["x_m"])
        mem["x_m"], mem["started"] = x, mem["started"] | valid
        return x


ESTIMATORS = {"none": PassThrough, "kalman": RandomWalkKalman}
