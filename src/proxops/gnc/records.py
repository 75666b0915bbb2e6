"""Typed records that cross between the GNC side and the loop: navigation state and commands."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class NavState:
    """What a controller may know, for a batch of trials (n_trials first).

    Attributes
    ----------
    t_s : float
        Mission time.
    step : int
        Integer step index (t_s = step * dt_s).
    r_lvlh_m : (n_trials, 3)
        Position estimate from the sensor, or the filter when one is used.
    v_lvlh_mps : (n_trials, 3)
        Velocity known to navigation: the initial velocity plus reported burns,
        propagated with the CW model (dead reckoning).
    valid : (n_trials,) bool
        False until a first measurement arrived.
    r_plan_lvlh_m : (n_trials, 3) or None
        `paper` profile only: the exact position fix the paper's deliberative
        planner solved from (SPEC.md); None in the `physical` profile.
    """

    t_s: float
    step: int
    r_lvlh_m: np.ndarray
    v_lvlh_mps: np.ndarray
    valid: np.ndarray
    r_plan_lvlh_m: np.ndarray | None = None


@dataclass(frozen=True)
class Command:
    """A controller's decision for a batch of trials.

    Attributes
    ----------
    v_des_lvlh_mps : (n_trials, 3)
        Desired velocity after the burn.
    fire : (n_trials,) bool
        Whether to burn at all.
    hold_steps : (n_trials,) int
        Steps until the controller wants to be called again (>= 1): the burn's
        duration for a Sense-Plan-Act cycle, 1 for a reactive controller.
    mode : (n_trials,) int8
        Controller-defined mode code, recorded for plots and the viewer.
    """

    v_des_lvlh_mps: np.ndarray
    fire: np.ndarray
    hold_steps: np.ndarray
    mode: np.ndarray
