"""Typed records that cross between the GNC side and the loop: navigation state and commands."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NavState:
    """What a controller may know, for a batch of trials (n_trials first).

    Attributes
    ----------
    t_s : (n_trials,) float
        Mission time of each trial, s.
    step : (n_trials,) int
        Integer step index of each trial (t_s = step * dt_s).
    r_lvlh_m : (n_trials, 3) float
        Position estimate relative to the CW origin in the target's LVLH frame, m:
        from the sensor, or the filter when one is used (NaN before a first fix).
    v_lvlh_mps : (n_trials, 3) float
        Velocity known to navigation in LVLH, m/s: the initial velocity plus the
        burns the IMU reported, propagated with the CW model (dead reckoning), or
        the 6-state filter's estimate.
    valid : (n_trials,) bool
        False until a first measurement arrived.
    r_plan_lvlh_m : (n_trials, 3) float or None
        `paper` profile only: the exact position fix the paper's deliberative
        planner solved from, LVLH, m; None in the `physical` profile.
    blind_fixes : (n_trials,) int or None
        How many due measurements in a row have dropped out since the latest
        valid fix (0: this step's arrived), so the position is dead-reckoned;
        None where navigation does not count them (it does where it keeps the
        camera's velocity check, `proxops.gnc.navigation.VelocityCheck`).
    """

    t_s: np.ndarray
    step: np.ndarray
    r_lvlh_m: np.ndarray
    v_lvlh_mps: np.ndarray
    valid: np.ndarray
    r_plan_lvlh_m: np.ndarray | None = None
    blind_fixes: np.ndarray | None = None


@dataclass(frozen=True)
class Command:
    """A controller's decision for a batch of trials.

    Attributes
    ----------
    v_des_lvlh_mps : (n_trials, 3) float
        Desired velocity after the burn, LVLH, m/s (the thrusters deliver the change
        from navigation's velocity, within their limits).
    fire : (n_trials,) bool
        Whether to burn at all.
    hold_steps : (n_trials,) int
        Steps until the controller wants to be called again (>= 1): the burn's
        duration for a Sense-Plan-Act cycle, 1 for a reactive controller.
    mode : (n_trials,) int8
        Index into the controller's ``mode_names``: the mode it chose (recorded
        per step for plots and the viewer).
    memory : dict of (n_trials, ...) arrays, or None
        The controller's new memory for these trials (None: unchanged). A
        controller returns its memory here instead of mutating its input.
    """

    v_des_lvlh_mps: np.ndarray
    fire: np.ndarray
    hold_steps: np.ndarray
    mode: np.ndarray
    memory: dict[str, np.ndarray] | None = None
