"""What both docking environments are built on: their engine options, and a batch of episodes on one engine state.

`EngineOptions` holds and validates the options that pick the engine's models and the
starts (profile, sensor, filter, approach, time step and limit, the start box);
``proxops/Docking-v0``'s `proxops.gym.v0.EnvOptions` and ``proxops/Docking-v1``'s
`proxops.gym.task.TaskOptions` add their own to it. `EpisodeBatch` holds the engine
model and the batched state of n episodes, with their seeding, start draws, action
checks and outcome information; each environment's core (`proxops.gym.docking.TaskBatch`
for v1) adds its step and reward.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from proxops.sim import OUTCOME_NAMES, Model, RunConfig, init_state, metrics


@dataclass(frozen=True)
class EngineOptions:
    """The engine options of a docking environment (keyword arguments of `gymnasium.make`), validated.

    Attributes
    ----------
    env_id : str
        The environment's Gymnasium id, which every error message starts with (a class constant).
    profile, sensor, filter, approach : str
        The model profile, position sensor, estimator and approach ("rbar" or "vbar"), as for `proxops run`.
    dt_s, max_time_s : float or None
        The engine's time step and the episode's time limit, s (None: the profile's).
    r0_lvlh_m : (3,) tuple or None
        A fixed start (offset from the CW origin), m; None draws one per episode uniformly in the box
        `r0_low_m` .. `r0_high_m`.
    r0_low_m, r0_high_m : (3,) tuple
        Corners of the start box in the target's LVLH frame, m (default: the paper's R-bar grid,
        2.54 to 12.7 m along x, +-1.27 m along y, +-0.94 m along z).
    """

    env_id: ClassVar[str] = "proxops/Docking"

    profile: str = "physical"
    sensor: str = "exact"
    filter: str = "none"
    approach: str = "rbar"
    dt_s: float | None = None
    max_time_s: float | None = None
    r0_lvlh_m: tuple[float, float, float] | None = None
    r0_low_m: tuple[float, float, float] = (2.54, -1.27, -0.94)
    r0_high_m: tuple[float, float, float] = (12.7, 1.27, 0.94)

    @classmethod
    def from_kwargs(cls, kwargs: dict):
        """The options from keyword arguments, validated (ValueError naming an unknown option or a bad value; see `check`)."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ValueError(f"{cls.env_id}: unknown option(s) {', '.join(unknown)}; available: {', '.join(sorted(known))}")
        opts = cls(**kwargs)
        opts.check()
        return opts

    def to_dict(self) -> dict:
        """The options as a JSON-ready dict (what `from_kwargs` takes back)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def check(self) -> None:
        """Raise ValueError naming the first bad option (see `config`)."""
        self.config()

    def config(self) -> RunConfig:
        """The engine configuration the environment runs (controller ``none``: the agent's actions fly it).

        Raises
        ------
        ValueError
            Naming the option: an unknown profile, sensor, filter or approach, a non-positive time, a
            start that is not three finite numbers (m), an inverted box, a `dt_s` or a start beyond the
            limits of `proxops run`, or a start (box) inside the keep-out sphere.
        """
        from proxops.gnc.estimators import ESTIMATORS
        from proxops.profiles import APPROACH_PORTS_M, PROFILES
        from proxops.truth.sensors import SENSORS

        for name, value, known in (("profile", self.profile, PROFILES), ("sensor", self.sensor, SENSORS),
                                   ("filter", self.filter, ESTIMATORS), ("approach", self.approach, APPROACH_PORTS_M)):
            if value not in known:
                raise ValueError(f"{self.env_id}: option {name}={value!r} is unknown; available: {', '.join(known)}")
        for name in ("dt_s", "max_time_s"):
            if getattr(self, name) is not None:
                self.check_number(name, positive=True)
        for name in ("r0_lvlh_m", "r0_low_m", "r0_high_m"):
            v = getattr(self, name)
            if v is not None and (np.shape(v) != (3,) or not np.isfinite(np.asarray(v, dtype=float)).all()):
                raise ValueError(f"{self.env_id}: option {name} must be three finite numbers (m), got {v!r}")
        if np.any(np.asarray(self.r0_low_m) > np.asarray(self.r0_high_m)):
            raise ValueError(f"{self.env_id}: option r0_low_m {self.r0_low_m} exceeds r0_high_m {self.r0_high_m}")
        self._check_limits(PROFILES[self.profile].keepout_radius_m)
        return RunConfig(profile=self.profile, sensor=self.sensor, filter=self.filter, approach=self.approach,
                         dt_s=self.dt_s, max_time_s=self.max_time_s, arch="none")

    def check_number(self, name: str, positive: bool = False, non_negative: bool = False) -> None:
        """ValueError unless option `name` is a finite number (and positive, or non-negative, where asked)."""
        v = getattr(self, name)
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and bool(np.isfinite(v))
        if not ok or (positive and v <= 0) or (non_negative and v < 0):
            kind = "a positive" if positive else "a non-negative" if non_negative else "a"
            raise ValueError(f"{self.env_id}: option {name} must be {kind} finite number, got {v!r}")

    def _check_limits(self, keepout_m: float | None) -> None:
        """The limits `proxops run` puts on --dt and --ic, and no start inside the keep-out sphere (checked here,
        not at some later autoreset that happens to draw such a start)."""
        from proxops.sim.config import MAX_DT_S, MAX_OFFSET_M, MIN_DT_S

        if self.dt_s is not None and not MIN_DT_S <= self.dt_s <= MAX_DT_S:
            raise ValueError(f"{self.env_id}: option dt_s must lie in [{MIN_DT_S:g}, {MAX_DT_S:g}] s (as `proxops run --dt`), "
                             f"got {self.dt_s!r}")
        named = ("r0_lvlh_m",) if self.r0_lvlh_m is not None else ("r0_low_m", "r0_high_m")
        for name in named:
            far = float(np.abs(np.asarray(getattr(self, name), dtype=float)).max())
            if far > MAX_OFFSET_M:
                raise ValueError(f"{self.env_id}: option {name} {getattr(self, name)} holds an offset of {far:.3g} m, beyond the "
                                 f"{MAX_OFFSET_M:g} m a relative-motion model covers (as `proxops run --ic`)")
        if keepout_m is None:
            return
        if self.r0_lvlh_m is not None:
            d = float(np.linalg.norm(self.r0_lvlh_m))
            if d < keepout_m:
                raise ValueError(f"{self.env_id}: option r0_lvlh_m {self.r0_lvlh_m} is {d:.3g} m from the CW origin, inside the "
                                 f"target's keep-out sphere ({keepout_m:g} m) of the {self.profile} profile")
            return
        closest = np.clip(0.0, np.asarray(self.r0_low_m, dtype=float), np.asarray(self.r0_high_m, dtype=float))
        d = float(np.linalg.norm(closest))
        if d < keepout_m:
            raise ValueError(f"{self.env_id}: the start box r0_low_m {self.r0_low_m} .. r0_high_m {self.r0_high_m} reaches "
                             f"into the target's keep-out sphere ({keepout_m:g} m around the CW origin) of the {self.profile} "
                             f"profile: its point {closest.tolist()} is {d:.3g} m away; move the box out of the sphere")


def check_num_envs(num_envs, env_id: str) -> int:
    """`num_envs` as an int; ValueError unless it is a positive integer."""
    if not (isinstance(num_envs, (int, np.integer)) and not isinstance(num_envs, bool) and num_envs >= 1):
        raise ValueError(f"{env_id}: num_envs must be a positive integer, got {num_envs!r}")
    return int(num_envs)


class EpisodeBatch:
    """n episodes of a docking environment as one batched engine state: seeds, starts, action checks, outcomes.

    Parameters
    ----------
    opts : EngineOptions
        The environment's options (validated).
    n : int
        Number of episodes advanced together.

    Attributes
    ----------
    opts : EngineOptions
        The options.
    n : int
        Number of episodes.
    model : proxops.sim.Model
        The engine configuration (controller ``none``: the agent's actions fly it).
    limit_mps : float
        The thrusters' per-burn limit per axis, m/s.
    state : proxops.sim.State or None
        The batch's engine state (None before the first reset).
    engine_seed, next_trial : int
        The engine's seed and the next episode's trial id (its draws' key).
    rng : numpy.random.Generator
        The start draws.
    action_words : str
        What an action is, for the error a wrongly shaped one gets (a class constant).
    """

    action_words = "per axis"

    def __init__(self, opts: EngineOptions, n: int):
        self.opts = opts
        self.n = n
        self.model = Model.build(opts.config())
        self.limit_mps = float(self.model.profile.thruster.max_command_mps)
        self.state = None
        self.engine_seed = 0
        self.next_trial = 0
        self.rng = np.random.default_rng()

    def seed(self, seed: int | None) -> None:
        """Re-seed the start draws and the engine's noise (episode ids start again at 0)."""
        self.rng = np.random.default_rng(seed)
        self.engine_seed = int(self.rng.integers(0, 2**62))
        self.next_trial = 0

    def reset_seed(self, np_random, seed: int | None, options: dict | None, where: str) -> None:
        """A Gymnasium ``reset(seed=, options=)``'s seeding: re-seed from `np_random` when a seed is given (or first).

        Raises ValueError for reset options (the environment's options are given to `where`).
        """
        if options:
            raise ValueError(f"{self.opts.env_id}: reset() takes no options (got {sorted(options)}); pass them to {where}")
        if seed is not None or self.state is None:
            self.seed(int(np_random.integers(0, 2**62)))

    def check_stepping(self, ended: bool = False) -> None:
        """RuntimeError before the first reset, or where the (single) environment's episode has `ended`."""
        if self.state is None:
            raise RuntimeError(f"{self.opts.env_id}: call reset() before step()")
        if ended:
            raise RuntimeError(f"{self.opts.env_id}: the episode has ended; call reset()")

    def fresh(self, m: int):
        """Initial states of `m` new episodes (new starts, new trial ids, whatever `draw_more` draws)."""
        o = self.opts
        if o.r0_lvlh_m is not None:
            r0 = np.tile(np.asarray(o.r0_lvlh_m, dtype=np.float64), (m, 1))
        else:
            r0 = self.rng.uniform(np.asarray(o.r0_low_m, dtype=np.float64), np.asarray(o.r0_high_m, dtype=np.float64), (m, 3))
        more = self.draw_more(m)
        ids = self.next_trial + np.arange(m, dtype=np.int64)
        self.next_trial += m
        return init_state(self.model, r0, seed=self.engine_seed, trial_ids=ids, **more)

    def draw_more(self, m: int) -> dict:
        """More of `init_state`'s keywords for `m` new episodes, drawn after their starts (here: none)."""
        return {}

    def check_actions(self, actions, shape) -> np.ndarray:
        """Actions as float64 (n, 3); ValueError for a wrong shape or a non-finite value (nothing stepped)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != shape:
            raise ValueError(f"{self.opts.env_id}: action must have shape {shape} ({self.action_words}), got {a.shape}")
        bad = ~np.isfinite(a).reshape(-1, 3).all(axis=1)
        if bad.any():
            where = "" if len(shape) == 1 else f" for environment(s) {np.flatnonzero(bad)[:10].tolist()}"
            raise ValueError(f"{self.opts.env_id}: action holds NaN or infinite values{where}; no environment was stepped")
        return a.reshape(-1, 3)

    def outcome_info(self, state=None) -> dict:
        """Outcome names, trial ids and the trial metrics (`proxops.sim.METRICS`) of `state` (default: the batch's), as arrays."""
        state = self.state if state is None else state
        out = {"outcome": np.array([OUTCOME_NAMES.get(int(c), "running") for c in state.outcome], dtype=object),
               "trial_id": state.trial_id.copy()}
        out.update({k: np.asarray(v) for k, v in metrics(self.model, state).items()})
        return out
