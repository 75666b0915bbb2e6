"""``proxops/Docking-v1``: the batched core of the learning task and its single Gymnasium environment.

`TaskBatch` advances n episodes as one batched engine state, one decision at a
time; `DockingEnvV1` is it with one episode, and `proxops.gym.SB3VecEnv` is it
with many, under Stable-Baselines3's vector-env semantics. The task itself
(observation, action, reward, options) is described in `proxops.gym.task`.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium import spaces

from proxops._rows import l1, l2
from proxops.gnc.records import Command, NavState
from proxops.gym import task as T
from proxops.gym.episodes import EpisodeBatch
from proxops.rng import Stream
from proxops.sim import Outcome, can_coast, coast, step


@dataclass(frozen=True)
class _Hold:
    """The agent's desired velocities as a controller the engine's step can call, holding for one decision."""

    v_des_lvlh_mps: np.ndarray
    fire: np.ndarray
    hold_steps: int
    name: str = "agent"

    def command(self, nav: NavState, memory) -> Command:
        n = nav.r_lvlh_m.shape[0]
        return Command(self.v_des_lvlh_mps, self.fire, np.full(n, self.hold_steps, np.int64), np.zeros(n, np.int8))


def spaces_v1() -> tuple[spaces.Box, spaces.Box]:
    """One environment's (observation space, action space): float32 Box(-1, 1) of 12 and of 3."""
    return (spaces.Box(-1.0, 1.0, (T.OBS_DIM_V1,), np.float32), spaces.Box(-1.0, 1.0, (3,), np.float32))


class TaskBatch(EpisodeBatch):
    """n episodes of the docking task as one batched engine state (the core of every v1 environment).

    Parameters
    ----------
    opts : TaskOptions
        The task's options (validated).
    n : int
        Number of episodes advanced together.

    Attributes
    ----------
    opts : TaskOptions
        The task's options.
    n, model, limit_mps, state, engine_seed, next_trial, rng
        As `proxops.gym.episodes.EpisodeBatch` (`limit_mps`: an action of 1 on an axis; `rng` also
        draws the initial velocities and dispersed parameters).
    hold : int
        Engine steps per decision.
    observe : Observer
        Observation from a `NavState`.
    limit : SpeedLimit
        The task's speed limit.
    rta : SimplexRTA or None
        The run-time assurance (``safety="simplex"``).
    dispersions : dict
        {parameter: (low, high)} drawn per episode.
    returns : (n,) float
        Each episode's return so far.
    overrides : (n,) int
        Each episode's run-time-assurance overrides so far.
    nav : NavState or None
        What a controller sees at each episode's next decision (the observation's source).
    action_words : str
        What an action is, for the error a wrongly shaped one gets.
    """

    action_words = "in [-1, 1] per axis"

    def __init__(self, opts: T.TaskOptions, n: int):
        super().__init__(opts, n)
        self.hold = T.decision_steps(opts, self.model)
        self.observe = T.observer(opts, self.model)
        self.limit = self.observe.limit
        self.rta = T.rta(opts, self.model)
        self.dispersions = opts.dispersion_ranges()
        self._coasts = can_coast(self.model)
        self.nav = None
        self.returns = np.zeros(n)
        self.overrides = np.zeros(n, np.int64)

    def draw_more(self, m: int) -> dict:
        """The initial velocities (`v0_sigma_mps`) and dispersed parameters of `m` new episodes."""
        o = self.opts
        v0 = self.rng.normal(0.0, o.v0_sigma_mps, (m, 3)) if o.v0_sigma_mps > 0 else None
        params = {k: self.rng.uniform(lo, hi, m) for k, (lo, hi) in self.dispersions.items()} or None
        return {"v0_lvlh_mps": v0, "params": params}

    def preview(self, state) -> NavState:
        """What a controller would see at each trial's next step: navigation after that step's measurement.

        The measurement is the one the engine's step will take there (a trial's draws are a pure
        function of its key and the step), so this is the `NavState` a controller in a study gets.
        """
        model = self.model
        sensor = model.components(state.params)["sensor"] if state.params else model.sensor
        meas = sensor.measure(state.r_lvlh_m, state.v_lvlh_mps, Stream(state.keys["sensor"]), state.step)
        mem = model.navigator.sense(state.nav, meas)
        nav = model.navigator.state(mem, state.step * model.dt_s, state.step)
        if self.opts.observe == "truth":
            nav = NavState(nav.t_s, nav.step, state.r_lvlh_m.copy(), state.v_lvlh_mps.copy(), np.ones(len(state), bool))
        return nav

    def start(self, idx: np.ndarray | None = None) -> None:
        """Fresh episodes for all environments (idx None) or for those at `idx`."""
        if idx is None:
            self.state = self.fresh(self.n)
            self.nav = self.preview(self.state)
            self.returns[:] = 0.0
            self.overrides[:] = 0
            return
        rows = self.fresh(idx.size)
        self.state = self.state.put(idx, rows)
        nav = self.preview(rows)
        self.nav = NavState(*(_put(a, idx, b) for a, b in zip(_fields(self.nav), _fields(nav))))
        self.returns[idx] = 0.0
        self.overrides[idx] = 0

    def advance(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
        """One decision of every environment: (reward, terminated, truncated, info arrays); updates `state`, `nav`."""
        model, o, state, nav = self.model, self.opts, self.state, self.nav
        v_des = T.desired_velocity(o, self.limit_mps, actions, nav)
        n = len(state)
        speed_ovr = keep_ovr = np.zeros(n, bool)
        if self.rta is not None:
            v_des, speed_ovr, keep_ovr = self.rta.filter(nav.r_lvlh_m, v_des)
        fire = np.ones(n, bool) if o.action == "velocity" else (np.asarray(actions) != 0.0).any(axis=1) | speed_ovr | keep_ovr
        port = model.port_lvlh_m
        d0 = l2(state.r_lvlh_m - port)
        new = step(model, state, _Hold(v_des, fire, self.hold))
        dv = l1(new.telemetry.dv_lvlh_mps)
        if self._coasts:
            new = coast(model, new)
        else:
            for _ in range(self.hold - 1):
                new = step(model, new)
        d1 = l2(new.r_lvlh_m - port)
        speed = l2(new.v_lvlh_mps)
        vmax = self.limit(d1)
        oc = new.outcome
        docked, collided = oc == Outcome.DOCKED, (oc == Outcome.COLLISION) | (oc == Outcome.DIVERGED)
        out = (oc == Outcome.RUNNING) & (l2(new.r_lvlh_m) > o.max_distance_m)
        comp = {
            "progress": o.progress_weight * (np.log1p(d0 / o.progress_scale_m) - np.log1p(d1 / o.progress_scale_m)),
            "delta_v": -o.delta_v_weight * dv,
            "speed_limit": -o.speed_limit_weight * np.maximum(speed - vmax, 0.0) / vmax,
            "docking": np.where(docked, o.dock_bonus, 0.0),
            "collision": np.where(collided, -o.collision_penalty, 0.0),
        }
        reward = sum(comp.values())
        terminated = docked | collided
        truncated = ~terminated & ((oc == Outcome.TIMEOUT) | out)
        self.state, self.nav = new, self.preview(new)
        self.returns += reward
        self.overrides += speed_ovr | keep_ovr
        info = {"reward_components": comp, "speed_mps": speed, "speed_limit_mps": vmax, "speed_limit_violated": speed > vmax,
                "truncated_by": np.where(oc == Outcome.TIMEOUT, "time", np.where(out, "bounds", "")),
                "rta_speed_override": speed_ovr, "rta_keepout_override": keep_ovr, "rta_overrides": self.overrides.copy()}
        return reward, terminated, truncated, info


def _fields(nav: NavState) -> tuple:
    return (nav.t_s, nav.step, nav.r_lvlh_m, nav.v_lvlh_mps, nav.valid, nav.r_plan_lvlh_m, nav.blind_fixes)


def _put(full, idx, part):
    if full is None or part is None:
        return None
    out = np.array(full, copy=True)
    out[idx] = part
    return out


def row_info(arrays: dict, i: int) -> dict:
    """Environment `i`'s info dict (plain Python values) from batched info arrays (nested dicts too)."""
    return {k: row_info(v, i) if isinstance(v, dict) else v[i].item() if hasattr(v[i], "item") else v[i] for k, v in arrays.items()}


def rows_info(arrays: dict, n: int) -> list[dict]:
    """Every environment's info dict (plain Python values) from batched info arrays (nested dicts too)."""
    cols = [rows_info(v, n) if isinstance(v, dict) else np.asarray(v).tolist() for v in arrays.values()]
    return [dict(zip(arrays, row)) for row in zip(*cols)] if cols else [{} for _ in range(n)]


class DockingEnvV1(gymnasium.Env):
    """``proxops/Docking-v1``, one episode at a time (the task: `proxops.gym.task`).

    Parameters
    ----------
    **options
        The fields of `TaskOptions` (``profile``, ``sensor``, ``decision_dt_s``, ``safety``, ...,
        ``render_mode``), as given to `gymnasium.make`.

    Attributes
    ----------
    options : TaskOptions
        The task's options, as validated.
    core : TaskBatch
        The batched task with one episode (its engine `model` and `state`).
    observation_space : gymnasium.spaces.Box
        (12,) float32 in [-1, 1] (`proxops.gym.task`).
    action_space : gymnasium.spaces.Box
        (3,) float32 in [-1, 1]: desired velocity (or delta-v) per axis over the thrusters' per-burn limit.
    render_mode : str or None
        None or "rgb_array".
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    """`render()` returns an RGB image of the approach (``render_mode="rgb_array"``)."""

    def __init__(self, **options):
        self.options = T.TaskOptions.from_kwargs(options)
        self.render_mode = self.options.render_mode
        self.core = TaskBatch(self.options, 1)
        self.observation_space, self.action_space = spaces_v1()
        self._done = True
        self._trace: list[np.ndarray] = []

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode; returns (observation (12,) float32, info).

        Parameters
        ----------
        seed : int or None
            Re-seeds the start draws and the engine's noise (None: continue the current streams).
        options : None
            Must be empty: the task's options are given to `gymnasium.make`.
        """
        super().reset(seed=seed)
        self.core.reset_seed(self.np_random, seed, options, "gymnasium.make")
        self.core.start()
        self._done = bool(self.core.state.outcome[0] != Outcome.RUNNING)
        self._trace = [self.core.state.r_lvlh_m[0].copy()]
        return self.core.observe(self.core.nav)[0], row_info(self.core.outcome_info(), 0)

    def step(self, action):
        """Fly one decision (`decision_dt_s`) with `action` (3,) in [-1, 1]; returns (obs, reward, terminated, truncated, info).

        `info` holds ``reward_components``, the speed and the speed limit (m/s, true state),
        ``speed_limit_violated``, the run-time assurance's overrides, ``truncated_by``
        ("time", "bounds" or ""), the outcome name and the trial's metrics.
        """
        core = self.core
        core.check_stepping(self._done)
        a = core.check_actions(action, (3,))
        reward, term, trunc, info = core.advance(a)
        self._done = bool(term[0] or trunc[0])
        self._trace.append(core.state.r_lvlh_m[0].copy())
        out = row_info({**info, **core.outcome_info()}, 0)
        return core.observe(core.nav)[0], float(reward[0]), bool(term[0]), bool(trunc[0]), out

    def render(self):
        """The approach as an (H, W, 3) uint8 image (``render_mode="rgb_array"``; None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        from proxops.gym.render import approach_image

        core = self.core
        if core.state is None:
            raise RuntimeError(f"{T.ENV_ID_V1}: call reset() before render()")
        return approach_image(core.model, np.array(self._trace), core.state, core.limit)
