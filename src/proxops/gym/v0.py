"""``proxops/Docking-v0``: the engine's step one time step at a time, with delta-v actions in m/s.

``import proxops.gym`` registers it (``proxops/Docking-v1``, `proxops.gym.docking`, is the task designed for learning):

    env = gymnasium.make("proxops/Docking-v0", profile="physical", sensor="laser", filter="kalman")
    envs = gymnasium.make_vec("proxops/Docking-v0", num_envs=4096, vectorization_mode="vector_entry_point")

The vector environment (`DockingVectorEnv`) advances all its environments as
one batched `proxops.sim.State` through the same `proxops.sim.step` that
studies use; the single environment (`DockingEnv`) is the same with one.

Observation (float64, 7): the navigation estimate of the position (m) and
velocity (m/s) in the target's LVLH frame, then the mission time (s). Before
the first measurement the position is navigation's dead-reckoned deployment
prior. The agent never sees the truth.

Action (float64, 3): a delta-v command per axis, m/s, clipped to +-`limit` per
axis and applied through the profile's thrusters at every step: the commanded
velocity is navigation's velocity plus the action. In the `physical` profile the
limit is the per-burn saturation and the thrusters add their minimum impulse bit
and errors; in the `paper` profile the limit is the paper's 1 in/s and the
paper's thruster rules apply to the commanded velocity (its L1 norm capped at
1 in/s). A zero action is a coast. The IMU reports each burn to navigation.

Reward per step (all weights are options): ``progress_per_m`` times the decrease
of the true distance to the docking port (m), minus ``fuel_per_mps`` times the
delivered delta-v (L1, m/s), plus ``dock_bonus`` on docking, minus
``collision_penalty`` on a collision (or divergence). ``terminated`` on docked,
collision or diverged; ``truncated`` at the profile's time limit. ``info`` holds
the outcome name and the trial metrics (`proxops.sim.METRICS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from proxops._rows import l1, l2
from proxops.gnc import controllers
from proxops.gnc.navigation import Navigator
from proxops.gnc.records import Command, NavState
from proxops.gym.episodes import EngineOptions, EpisodeBatch, check_num_envs
from proxops.sim import Outcome, step

ENV_ID = "proxops/Docking-v0"
"""The Gymnasium id that ``import proxops.gym`` registers."""

OBS_DIM = 7
"""Observation length: estimated position (3, m), velocity (3, m/s), mission time (s)."""


@dataclass(frozen=True)
class EnvOptions(EngineOptions):
    """Every option of the docking environments (keyword arguments of `gymnasium.make`).

    Attributes
    ----------
    profile, sensor, filter, approach, dt_s, max_time_s, r0_lvlh_m, r0_low_m, r0_high_m
        The engine's models, time step and limit, and the starts: see `proxops.gym.episodes.EngineOptions`.
    progress_per_m, fuel_per_mps, dock_bonus, collision_penalty : float
        Reward weights (see the module docstring).
    env_id : str
        ``proxops/Docking-v0``, which its error messages start with.
    """

    env_id: ClassVar[str] = ENV_ID

    progress_per_m: float = 100.0
    fuel_per_mps: float = 100.0
    dock_bonus: float = 10.0
    collision_penalty: float = 10.0

    def check(self) -> None:
        """Raise ValueError naming the first bad option: the engine's (`config`), then a non-finite reward weight."""
        self.config()
        for name in ("progress_per_m", "fuel_per_mps", "dock_bonus", "collision_penalty"):
            self.check_number(name)


@dataclass(frozen=True)
class _ActionController:
    """The agent's delta-v commands, as a controller the engine's step can call."""

    dv_lvlh_mps: np.ndarray
    name: str = "agent"

    def command(self, nav: NavState, memory) -> Command:
        n = nav.r_lvlh_m.shape[0]
        fire = (self.dv_lvlh_mps != 0.0).any(axis=1)  # a zero action is a coast, in every profile
        return Command(nav.v_lvlh_mps + self.dv_lvlh_mps, fire, np.ones(n, np.int64), np.zeros(n, np.int8))


class _Batch(EpisodeBatch):
    """The shared core: a model, a batched state of n environments, resets, rewards and observations."""

    action_words = "delta-v per axis, m/s"

    def reset(self, np_random, seed, options, where: str):
        """The environments' reset: re-seed when asked (or first), then fresh episodes for all of them."""
        self.reset_seed(np_random, seed, options, where)
        self.state = self.fresh(self.n)
        return self.state

    def observe(self, state) -> np.ndarray:
        nav = state.nav
        r = Navigator.best_position(nav)
        return np.concatenate([r, nav["v_mps"], (state.step * self.model.dt_s)[:, None]], axis=1)

    def check_actions(self, actions, shape) -> np.ndarray:
        """Actions as float64 (n, 3), clipped to the per-burn limit; ValueError for a wrong shape or a non-finite value."""
        return np.clip(super().check_actions(actions, shape), -self.limit_mps, self.limit_mps)

    def advance(self, state, dv):
        """Step `state` with delta-v commands `dv`; returns (new state, reward, terminated, truncated)."""
        port = self.model.port_lvlh_m
        d_before = l2(state.r_lvlh_m - port)
        new = step(self.model, state, _ActionController(dv))
        o = self.opts
        reward = o.progress_per_m * (d_before - l2(new.r_lvlh_m - port)) - o.fuel_per_mps * l1(new.telemetry.dv_lvlh_mps)
        oc = new.outcome
        reward = reward + np.where(oc == Outcome.DOCKED, o.dock_bonus, 0.0)
        reward = reward - np.where((oc == Outcome.COLLISION) | (oc == Outcome.DIVERGED), o.collision_penalty, 0.0)
        terminated = (oc == Outcome.DOCKED) | (oc == Outcome.COLLISION) | (oc == Outcome.DIVERGED)
        return new, reward, terminated, oc == Outcome.TIMEOUT

    def info(self, state, mask=None) -> dict:
        """Outcome names and trial metrics of the environments (vector form: arrays with `_key` masks)."""
        out = self.outcome_info(state)
        if mask is not None:
            for k in list(out):
                out["_" + k] = mask.copy()
        return out


OBS_BOUND = np.array([1e5, 1e5, 1e5, 1e3, 1e3, 1e3, 1e9])
"""Observation bounds: +-100 km, +-1 km/s, time up to 1e9 s (far beyond any proximity operation)."""


def _spaces(limit: float):
    obs = spaces.Box(-OBS_BOUND * np.r_[np.ones(6), 0.0], OBS_BOUND, (OBS_DIM,), np.float64)
    act = spaces.Box(-limit, limit, (3,), np.float64)
    return obs, act


class _Options:
    """The options of an environment built on a `_Batch` (its ``_core``)."""

    @property
    def options(self) -> EnvOptions:
        """The environment's options, as validated."""
        return self._core.opts


class DockingEnv(_Options, gymnasium.Env):
    """One docking episode at a time (see the module docstring for spaces and reward).

    Parameters
    ----------
    **options
        The fields of `EnvOptions` (``profile``, ``sensor``, ``filter``, ...), as given to `gymnasium.make`.

    Attributes
    ----------
    observation_space : gymnasium.spaces.Box
        (7,) float64: estimated position (m) and velocity (m/s) in LVLH, then mission time (s).
    action_space : gymnasium.spaces.Box
        (3,) float64: delta-v per axis, m/s, within +-the profile's per-burn limit.
    """

    metadata = {"render_modes": []}
    """No rendering: watch a trial with `proxops view` instead."""

    def __init__(self, **options):
        self._core = _Batch(EnvOptions.from_kwargs(options), 1)
        self.observation_space, self.action_space = _spaces(self._core.limit_mps)
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode; returns (observation (7,), info).

        Parameters
        ----------
        seed : int or None
            Re-seeds the initial-offset draws and the engine's noise (None: continue the current streams).
        options : None
            Must be empty: the environment's options are given to `gymnasium.make`.
        """
        super().reset(seed=seed)
        state = self._core.reset(self.np_random, seed, options, "gymnasium.make")
        self._done = bool(state.outcome[0] != Outcome.RUNNING)
        return self._core.observe(state)[0], self._scalar_info()

    def step(self, action):
        """Fly one time step with a delta-v `action` (3,), m/s in LVLH.

        Returns (observation, reward, terminated, truncated, info); `info` holds the outcome name
        and the trial's metrics. Raises ValueError for a wrong shape or a non-finite action.
        """
        core = self._core
        core.check_stepping(self._done)
        dv = core.check_actions(action, (3,))
        core.state, reward, term, trunc = core.advance(core.state, dv)
        self._done = bool(term[0] or trunc[0])
        return core.observe(core.state)[0], float(reward[0]), bool(term[0]), bool(trunc[0]), self._scalar_info()

    def _scalar_info(self) -> dict:
        info = self._core.info(self._core.state)
        return {k: (v[0].item() if hasattr(v[0], "item") else v[0]) for k, v in info.items()}


class DockingVectorEnv(_Options, VectorEnv):
    """`num_envs` docking episodes advanced as one batched engine state, with next-step autoreset.

    An environment that terminates or truncates is reset on the following
    `step` (its action there is ignored and it returns its first observation,
    reward 0), as `gymnasium.vector.AutoresetMode.NEXT_STEP` specifies.

    Parameters
    ----------
    num_envs : int
        Number of environments (trials advanced together).
    **options
        The fields of `EnvOptions`, as given to `gymnasium.make_vec`.

    Attributes
    ----------
    num_envs : int
        Number of environments.
    single_observation_space, observation_space : gymnasium.spaces.Box
        One environment's observation (7,) and the batch's (num_envs, 7): estimated position (m)
        and velocity (m/s) in LVLH, then mission time (s).
    single_action_space, action_space : gymnasium.spaces.Box
        One environment's action (3,) and the batch's (num_envs, 3): delta-v per axis, m/s.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    """No rendering; next-step autoreset."""

    def __init__(self, num_envs: int = 1, **options):
        self.num_envs = check_num_envs(num_envs, ENV_ID)
        self._core = _Batch(EnvOptions.from_kwargs(options), self.num_envs)
        self.single_observation_space, self.single_action_space = _spaces(self._core.limit_mps)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._pending = np.zeros(self.num_envs, bool)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start new episodes in every environment; returns (observations (num_envs, 7), info).

        Parameters
        ----------
        seed : int or None
            Re-seeds the initial-offset draws and the engine's noise: the same seed gives the same
            episodes (None: continue the current streams).
        options : None
            Must be empty: the options are given to `gymnasium.make_vec`.
        """
        super().reset(seed=seed)
        state = self._core.reset(self.np_random, seed, options, "gymnasium.make_vec")
        self._pending = state.outcome != Outcome.RUNNING
        return self._core.observe(state), self._core.info(state, np.ones(self.num_envs, bool))

    def step(self, actions):
        """Fly one time step of every environment with delta-v `actions` (num_envs, 3), m/s in LVLH.

        Returns (observations, rewards, terminated, truncated, info), each batched; `info` holds
        arrays of outcome names and metrics with ``_key`` masks. Environments that ended on the
        previous step are reset instead (their action is ignored). Raises ValueError, stepping no
        environment, for a wrong shape or a non-finite action.
        """
        core = self._core
        core.check_stepping()
        dv = core.check_actions(actions, (self.num_envs, 3))
        reset = self._pending
        n = self.num_envs
        if reset.any():
            idx = np.flatnonzero(reset)
            go = np.flatnonzero(~reset)
            reward, term, trunc = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
            state = core.state
            if go.size:
                moved, reward[go], term[go], trunc[go] = core.advance(state.take(go), dv[go])
                state = state.put(go, moved)
            state = state.put(idx, core.fresh(idx.size))
        else:
            state, reward, term, trunc = core.advance(core.state, dv)
        core.state = state
        ended = term | trunc
        self._pending = ended | (reset & (state.outcome != Outcome.RUNNING))
        return core.observe(state), reward, term, trunc, core.info(state, ended | reset)  # reset envs: their reset info


class ControllerPolicy:
    """A built-in (or registered) controller used as a policy of the vector environment.

    Given observations (n, 7) it returns delta-v actions (n, 3): when an
    environment's hold time has expired it calls the controller on a
    `NavState` built from the observation, and commands the change from the
    observed velocity to the controller's desired velocity; otherwise it
    coasts (zero action). Call `reset(mask)` with ``terminated | truncated``
    after each step (or after `DockingEnv.reset`): for a vector env the next
    call returns zero for those environments (their reset step, whose action
    the env ignores), and the controller starts afresh on the new episode's
    first observation.

    Parameters
    ----------
    env : DockingVectorEnv or DockingEnv
        The environment (wrapped or not) whose observations the policy maps.
    arch : str
        A registered controller name ("deliberative", "reactive", ...).

    Attributes
    ----------
    controller : Controller
        The controller, built with the environment profile's parameters for it.
    dt_s : float
        The environment's time step, s.
    """

    def __init__(self, env, arch: str):
        core = env.unwrapped._core
        prof = core.model.profile
        ctx = controllers.ControllerContext(prof.name, prof.n_radps, prof.dt_s, prof.port_lvlh_m, prof.controller_params.get(arch))
        self.controller = controllers.make(arch, ctx)
        self.dt_s = prof.dt_s
        n = core.n
        self._memory = self.controller.init_memory(n)
        self._wait = np.zeros(n, np.int64)
        self._skip = np.zeros(n, bool)
        self._vector = isinstance(env.unwrapped, VectorEnv)  # next-step autoreset: skip the reset step

    def reset(self, mask) -> None:
        """Start the controller afresh for the environments where `mask` (num_envs,) bool is True."""
        mask = np.asarray(mask, bool).reshape(-1)
        self._wait[mask] = 0
        if self._vector:
            self._skip |= mask
        if self._memory:
            fresh = self.controller.init_memory(int(mask.sum()))
            self._memory = {k: _assign(a, mask, fresh[k]) for k, a in self._memory.items()}

    def __call__(self, obs) -> np.ndarray:
        """Actions (n, 3), delta-v in m/s, for observations (n, 7) (or one observation (7,))."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        n = obs.shape[0]
        act = np.zeros((n, 3))
        due = (self._wait <= 0) & ~self._skip
        if due.any():
            idx = np.flatnonzero(due)
            r, v, t = obs[idx, :3], obs[idx, 3:6], obs[idx, 6]
            steps = np.rint(t / self.dt_s).astype(np.int64)
            nav = NavState(t, steps, r, v, np.ones(idx.size, bool), r.copy())
            mem = {k: a[idx] for k, a in self._memory.items()}
            cmd = self.controller.command(nav, mem)
            act[idx] = np.where(cmd.fire[:, None], cmd.v_des_lvlh_mps - v, 0.0)
            self._wait[idx] = np.maximum(np.asarray(cmd.hold_steps, np.int64), 1)
            if cmd.memory is not None:
                self._memory = {k: _assign(a, due, cmd.memory[k]) for k, a in self._memory.items()}
        self._wait[~self._skip] -= 1
        self._skip[:] = False
        return act


def _assign(full, mask, part):
    out = full.copy()
    out[mask] = part
    return out


__all__ = ["ENV_ID", "ControllerPolicy", "DockingEnv", "DockingVectorEnv", "EnvOptions"]
