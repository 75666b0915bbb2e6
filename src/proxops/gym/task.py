"""The docking task designed for learning (``proxops/Docking-v1``): options, observation, action, reward.

One decision every `decision_dt_s` (2 s by default): the agent's action holds
for that long while the engine steps in between (`proxops.sim.step`, then
`proxops.sim.coast` over the rest of the interval, the same bits as stepping).

Observation (float32, 12, each within [-1, 1]), built from what a controller
would see at the decision (`proxops.gnc.records.NavState`: navigation's estimate
after that step's measurement; ``observe="truth"`` gives the true state instead):

====  =====================================================================
0-2   position relative to the port / `max_distance_m` (LVLH)
3-5   the same, log-compressed: sign(x) log(1 + |x| / 1 cm) / log(1 + `max_distance_m` / 1 cm)
6-8   velocity / (2 x the thrusters' per-burn limit), clipped
9     mission time / the time limit
10    (speed - speed limit) / speed limit, clipped: positive where the limit is broken
11    1 where navigation has a position fix, else 0 (before the first one)
====  =====================================================================

Action (float32, 3, in [-1, 1]): ``action="velocity"`` (default) is the desired
velocity per axis in units of the thrusters' per-burn limit (what a proxops
controller commands: the thrusters deliver the change from navigation's
velocity); ``action="delta_v"`` is a delta-v per axis in the same units.

Reward per decision, each part a named weight and returned in
``info["reward_components"]``:

- ``progress``: `progress_weight` x the drop of ln(1 + d / `progress_scale_m`), d the
  true distance to the port (relative progress: a centimetre near the port counts
  as much as a metre far out);
- ``delta_v``: -`delta_v_weight` x the delivered delta-v (L1, m/s);
- ``speed_limit``: -`speed_limit_weight` x the relative excess of the true speed over
  the speed limit v0 + k n d at the end of the interval (`proxops.gym.safety.SpeedLimit`);
- ``docking``: +`dock_bonus` on docking;
- ``collision``: -`collision_penalty` on a collision (keep-out sphere or hard contact) or divergence.

``terminated`` on docked, collision or diverged; ``truncated`` at the time limit
or on leaving the sphere of `max_distance_m` about the target (``info["truncated_by"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from proxops._rows import l2
from proxops.gnc.records import NavState
from proxops.gym.episodes import EngineOptions
from proxops.gym.safety import SimplexRTA, SpeedLimit
from proxops.sim import RunConfig

ENV_ID_V1 = "proxops/Docking-v1"
"""The Gymnasium id of the learning task."""

OBS_DIM_V1 = 12
"""Observation length of ``proxops/Docking-v1`` (see the module docstring)."""

LOG_SCALE_M = 0.01
"""The length the log-compressed position features resolve (1 cm, the capture radius)."""

REWARD_COMPONENTS = ("progress", "delta_v", "speed_limit", "docking", "collision")
"""The names of the reward's parts, as in ``info["reward_components"]``."""

_CHOICES = {"action": ("velocity", "delta_v"), "observe": ("estimate", "truth"), "safety": ("none", "simplex"),
            "render_mode": (None, "rgb_array")}
_POSITIVE = ("decision_dt_s", "max_distance_m", "progress_scale_m", "speed_limit_v0_mps")
_FINITE = ("progress_weight", "delta_v_weight", "speed_limit_weight", "dock_bonus", "collision_penalty", "speed_limit_k")


@dataclass(frozen=True)
class TaskOptions(EngineOptions):
    """Every option of ``proxops/Docking-v1`` (keywords of `gymnasium.make`, `SB3VecEnv`, `make_vec_env`'s env_kwargs).

    Attributes
    ----------
    profile, sensor, filter, approach, dt_s, max_time_s, r0_lvlh_m, r0_low_m, r0_high_m
        The engine's models, its time step and the episode's time limit, and the starts (the paper's
        R-bar box by default): see `proxops.gym.episodes.EngineOptions`.
    params : dict
        Model parameters set over the profile's (`proxops params` lists them), e.g. ``{"laser_error": 0.05}``.
    dispersions : dict
        Parameters drawn per episode, uniform in [low, high]: ``{"laser_error": (0.05, 0.15)}``
        (those `proxops params` marks "per trial").
    v0_sigma_mps : float
        1-sigma of a normal initial velocity per axis, m/s (0: starts at rest).
    decision_dt_s : float
        The time between the agent's decisions, s (rounded to whole engine steps).
    action : str
        "velocity" (desired velocity) or "delta_v", per axis in units of the thrusters' per-burn limit.
    observe : str
        "estimate" (navigation's, what a controller sees) or "truth".
    max_distance_m : float
        The bounding sphere about the target: leaving it truncates the episode; also the position scale.
    speed_limit_v0_mps, speed_limit_k : float
        The speed limit v0 + k n d (m/s) at a distance d from the port.
    safety : str
        "simplex": the actions pass through `SimplexRTA` (counted in ``info``); "none": they do not.
    progress_weight, progress_scale_m, delta_v_weight, speed_limit_weight, dock_bonus, collision_penalty : float
        The reward's weights (module docstring).
    render_mode : str or None
        None or "rgb_array" (`render()` returns an (H, W, 3) uint8 image of the approach).
    env_id : str
        ``proxops/Docking-v1``, which its error messages start with.
    """

    env_id: ClassVar[str] = ENV_ID_V1

    params: dict | None = None
    dispersions: dict | None = None
    v0_sigma_mps: float = 0.0
    decision_dt_s: float = 2.0
    action: str = "velocity"
    observe: str = "estimate"
    max_distance_m: float = 20.0
    speed_limit_v0_mps: float = 0.01
    speed_limit_k: float = 2.0
    safety: str = "none"
    progress_weight: float = 10.0
    progress_scale_m: float = 0.1
    delta_v_weight: float = 1.0
    speed_limit_weight: float = 1.0
    dock_bonus: float = 20.0
    collision_penalty: float = 20.0
    render_mode: str | None = None

    def check(self) -> None:
        """Raise ValueError naming the first bad option (and check the engine configuration builds)."""
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{ENV_ID_V1}: option {name}={getattr(self, name)!r} is unknown; available: "
                                 f"{', '.join(map(str, allowed))}")
        for name in _POSITIVE:
            self.check_number(name, positive=True)
        for name in _FINITE:
            self.check_number(name)
        self.check_number("v0_sigma_mps", non_negative=True)
        for name in ("params", "dispersions"):
            if getattr(self, name) is not None and not isinstance(getattr(self, name), dict):
                raise ValueError(f"{ENV_ID_V1}: option {name} must be a dict of parameter names, got {getattr(self, name)!r}")
        self.config()
        self.dispersion_ranges()

    def config(self) -> RunConfig:
        """The engine's `RunConfig` (controller ``none``: the agent flies it) with `params` set; ValueError naming a bad option."""
        cfg = super().config()
        if self.params:
            try:
                cfg = replace(cfg, params=tuple(sorted(self.params.items())))
                cfg.resolved_profile()  # unknown names and bad values raise here
            except (KeyError, TypeError) as e:
                raise ValueError(f"{ENV_ID_V1}: {e}") from None
        return cfg

    def dispersion_ranges(self) -> dict[str, tuple[float, float]]:
        """{parameter: (low, high)} of `dispersions`, checked against the parameters' own limits."""
        if not self.dispersions:
            return {}
        from proxops import params as model_params

        profile = self.config().resolved_profile()
        out = {}
        for name, lh in self.dispersions.items():
            try:
                p = model_params.check_dispersible(name, profile)
                low, high = (float(x) for x in lh)
                p.check(low)
                p.check(high)
            except (KeyError, TypeError, ValueError) as e:
                raise ValueError(f"{ENV_ID_V1}: option dispersions[{name!r}] = {lh!r}: {e}") from None
            if low > high:
                raise ValueError(f"{ENV_ID_V1}: option dispersions[{name!r}] has low {low} > high {high}")
            out[name] = (low, high)
        return out


@dataclass(frozen=True)
class Observer:
    """The task's observation (float32, `OBS_DIM_V1`) from a `NavState`: the same in the env and in a study.

    Attributes
    ----------
    port_lvlh_m : (3,) array
        The docking port, m.
    max_distance_m : float
        The position scale (the task's bounding sphere), m.
    velocity_scale_mps : float
        The velocity scale (twice the thrusters' per-burn limit), m/s.
    max_time_s : float
        The episode's time limit, s.
    limit : SpeedLimit
        The speed limit.
    """

    port_lvlh_m: np.ndarray
    max_distance_m: float
    velocity_scale_mps: float
    max_time_s: float
    limit: SpeedLimit

    def __call__(self, nav: NavState) -> np.ndarray:
        """Observations (n, 12) float32 of the trials in `nav` (position features 0 where there is no fix yet)."""
        valid = np.asarray(nav.valid, bool) & np.isfinite(nav.r_lvlh_m).all(axis=1)
        rel = np.where(valid[:, None], nav.r_lvlh_m - self.port_lvlh_m, 0.0)
        v = np.asarray(nav.v_lvlh_mps, dtype=np.float64)
        d, speed = l2(rel), l2(v)
        vmax = self.limit(d)
        log = np.sign(rel) * np.log1p(np.abs(rel) / LOG_SCALE_M) / np.log1p(self.max_distance_m / LOG_SCALE_M)
        obs = np.concatenate([
            rel / self.max_distance_m, log, v / self.velocity_scale_mps,
            (np.asarray(nav.t_s, dtype=np.float64) / self.max_time_s)[:, None],
            np.where(valid, (speed - vmax) / vmax, 0.0)[:, None], valid[:, None].astype(np.float64),
        ], axis=1)
        return np.clip(obs, -1.0, 1.0).astype(np.float32)


def observer(opts: TaskOptions, model) -> Observer:
    """The `Observer` of a task with options `opts` on a built `proxops.sim.Model`."""
    prof = model.profile
    return Observer(model.port_lvlh_m.copy(), float(opts.max_distance_m), 2.0 * float(prof.thruster.max_command_mps),
                    model.max_steps * model.dt_s, speed_limit(opts, prof.n_radps))


def speed_limit(opts: TaskOptions, n_radps: float) -> SpeedLimit:
    """The task's `SpeedLimit`."""
    return SpeedLimit(float(opts.speed_limit_v0_mps), float(opts.speed_limit_k), float(n_radps))


def rta(opts: TaskOptions, model) -> SimplexRTA | None:
    """The task's run-time assurance (None unless ``safety="simplex"``)."""
    if opts.safety != "simplex":
        return None
    prof = model.profile
    return SimplexRTA(speed_limit(opts, prof.n_radps), tuple(prof.port_lvlh_m), prof.keepout_radius_m,
                      float(prof.capture_radius_m), decision_steps(opts, model) * model.dt_s)


def decision_steps(opts: TaskOptions, model) -> int:
    """Engine steps per decision: `decision_dt_s` over the time step, rounded, at least 1."""
    return max(1, int(round(opts.decision_dt_s / model.dt_s)))


def desired_velocity(opts: TaskOptions, limit_mps: float, action: np.ndarray, nav: NavState) -> np.ndarray:
    """The desired velocity (n, 3), m/s, an action (n, 3) in [-1, 1] commands (`action` option)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * limit_mps
    return a if opts.action == "velocity" else np.asarray(nav.v_lvlh_mps, dtype=np.float64) + a
