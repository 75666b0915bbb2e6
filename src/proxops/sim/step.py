"""One pure step of a batch (`step`), the state it starts from (`init_state`), and what a step decides."""

from __future__ import annotations

import numpy as np

from proxops import _jit
from proxops._rows import l1, l2
from proxops.models.decisions import unsafe_steps
from proxops.rng import Stream, trial_keys
from proxops.sim import commands
from proxops.sim.config import MAX_SEED
from proxops.sim.model import Model
from proxops.sim.outcomes import _RUNNING
from proxops.sim.state import _ALL, State, Telemetry, _take
from proxops.truth.thrusters import propellant_kg


def _check_shape(name, a, n):
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n, 3):
        raise ValueError(f"{name} must have shape (n_trials, 3) = ({n}, 3), got {a.shape}")
    return a


def init_state(model: Model, r0_lvlh_m, v0_lvlh_mps=None, *, seed: int = 0, trial_ids=None, draw_ids=None,
               params: dict | None = None) -> State:
    """The state of trials at step 0 (their outcome decided if they start captured).

    Parameters
    ----------
    model : Model
    r0_lvlh_m, v0_lvlh_mps : (n_trials, 3)
        Initial truth position, m, and velocity, m/s (zero if omitted), target LVLH.
    seed : int
        Study seed; with `trial_ids` it fixes every random draw of every trial.
    trial_ids : (n_trials,) int, default 0..n-1
    draw_ids : (n_trials,) int, default `trial_ids`
        What the random draws are keyed on with the seed: trials with the same draw id
        get the same noise (common random numbers: architectures compared pairwise).
    params : {name: (n_trials,) array}, optional
        Per-trial values of model parameters (`proxops.params`, those that may differ per trial).
    """
    n = np.asarray(r0_lvlh_m).shape[0]
    r = _check_shape("r0_lvlh_m", r0_lvlh_m, n).copy()
    v = np.zeros((n, 3)) if v0_lvlh_mps is None else _check_shape("v0_lvlh_mps", v0_lvlh_mps, n).copy()
    ids = np.arange(n, dtype=np.int64) if trial_ids is None else np.asarray(trial_ids, dtype=np.int64)
    if ids.shape != (n,):
        raise ValueError(f"trial_ids must have shape ({n},), got {ids.shape}")
    keepout = model.profile.keepout_radius_m
    if keepout is not None and (l2(r) < keepout).any():
        i = int(np.flatnonzero(l2(r) < keepout)[0])
        raise ValueError(f"initial position {r[i].tolist()} m (trial {int(ids[i])}) is inside the target's keep-out sphere "
                         f"({keepout:g} m around the CW origin)")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f"seed must lie in 0..2**63-1, got {seed}")
    draws = ids if draw_ids is None else np.asarray(draw_ids, dtype=np.int64)
    if draws.shape != (n,):
        raise ValueError(f"draw_ids must have shape ({n},), got {draws.shape}")
    trial_params = {}
    if params:
        from proxops import params as model_params

        model_params.check_exclusive(params)
    for name, vals in (params or {}).items():
        p = model_params.check_dispersible(name, model.profile)
        vals = np.asarray(vals, dtype=np.float64)
        if vals.shape != (n,):
            raise ValueError(f"params[{name!r}] must have shape ({n},), got {vals.shape}")
        for value in np.unique(vals).tolist():
            p.check(value)
        trial_params[name] = vals
    keys = trial_keys(seed, draws)
    imu = model.profile.imu
    if trial_params:
        imu = model.components(trial_params)["imu"]
    zeros = np.zeros(n, np.int64)
    outcome, collision, closest, closest_step, vmax_near, n_cone = _after_step(
        model, zeros, zeros, r, v, None, np.zeros(n, np.int8), np.zeros(n, np.int8), np.full(n, np.inf), zeros,
        np.zeros(n), zeros, finite_check=False)
    return State(
        trial_id=ids,
        step=np.zeros(n, np.int64),
        r_lvlh_m=r,
        v_lvlh_mps=v,
        nav=model.navigator.init_memory(r, v),
        ctrl=dict(model.controller.init_memory(n)),
        imu=imu.init_memory(Stream(keys["imu"])),
        keys=keys,
        next_due=np.zeros(n, np.int64),
        mode=np.zeros(n, np.int8),
        fuel_l1_mps=np.zeros(n),
        fuel_l2_mps=np.zeros(n),
        n_burns=np.zeros(n, np.int64),
        n_dropouts=np.zeros(n, np.int64),
        outcome=outcome,
        collision=collision,
        params=trial_params,
        closest_m=closest,
        closest_step=closest_step,
        vmax_near_mps=vmax_near,
        n_cone_violations=n_cone,
        passive_safety=np.tile(np.array([-1, 0, -1, 0], np.int64), (n, 1)),
        truth=model.propagator.init_memory(n),
    )


def _after_step(model: Model, steps, next_due, r, v, running, outcome, collision, closest, closest_step, vmax, n_cone,
                finite_check: bool = True):
    """What a step decides for each running trial (`running` a mask, None: all), on new arrays: divergence
    (with `finite_check`), the running diagnostics, capture and collision on the truth, the time limit
    (`proxops.models.decisions.after_step`). Returns (outcome, collision, closest, closest_step, vmax, n_cone).

    The `paper` profile tests capture only when a trial's controller is due (after each Sense-Plan-Act
    cycle); the `physical` profile at every step.
    """
    values, flags = model.decisions
    out = [a.copy() for a in (outcome, collision, closest, closest_step, vmax, n_cone)]
    mask = np.ones(r.shape[0], np.bool_) if running is None else running
    _after_step_kernel(steps, next_due, np.ascontiguousarray(r), np.ascontiguousarray(v), mask, *out, values, flags,
                       model.port_lvlh_m, model.docking_axis, finite_check)
    return tuple(out)


_after_step_kernel = _jit.loop("after_step")


def _passive_check(model: Model, state: State, sel, k, r, v) -> np.ndarray:
    """The passive-safety records (`State.passive_safety`) of the trials `sel` (at steps `k`, true states (r, v) after
    their burns), new rows, checked where due (`proxops.models.decisions.passive_check`)."""
    rows = np.array(state.passive_safety[sel], np.int64, order="C", copy=True)
    prop, n = model.propagator, rows.shape[0]
    if prop.kind == "cw":
        target, j2, atmosphere, table = np.zeros((0, 6)), 0.0, 0, np.zeros((n, 3))
    else:
        if state.params:
            prop = model.components(_take(state.params, sel))["propagator"]
        m = prop.orbit()
        target, j2, atmosphere = np.ascontiguousarray(state.truth["target_eci"][sel]), m.j2, m.atmosphere
        table = np.column_stack(_jit.per_trial(n, prop.density_setting(), prop.chaser_ballistic_m2_per_kg,
                                               prop.target_ballistic_m2_per_kg))
    values, flags = model.decisions
    _passive_kernel(np.ascontiguousarray(k), np.ascontiguousarray(r), np.ascontiguousarray(v), rows, target, j2,
                    atmosphere, table, model.drift_map, values, flags, model.port_lvlh_m, model.docking_axis)
    return rows


_passive_kernel = _jit.loop("passive_check")


def _scatter(full: np.ndarray, sel, part: np.ndarray) -> np.ndarray:
    if sel is _ALL:
        return part
    out = full.copy()
    out[sel] = part
    return out


def _scatter_dict(full: dict, sel, part: dict) -> dict:
    if sel is _ALL:
        return part
    return {k: _scatter(full[k], sel, part[k]) for k in full}


def step(model: Model, state: State, controller=None) -> State:
    """Advance every running trial by one dt; returns the new state (with this step's `telemetry`).

    For the trials whose controller is due: sense, estimate, command, actuate
    (thrusters, then the IMU's report to navigation). Then every running trial
    propagates; non-finite states are `DIVERGED`; capture, collision and the
    time limit are decided on the new step. Finished trials are left unchanged.

    Parameters
    ----------
    model : Model
    state : State
    controller : object with ``command(nav, memory) -> Command``, optional
        Used instead of `model.controller` for this step (the Gymnasium
        environments pass the agent's action this way).
    """
    ctrl = model.controller if controller is None else controller
    prof, dt = model.profile, model.dt_s
    k = state.step
    running = (state.outcome == _RUNNING) if state.outcome.any() else None  # None: every trial is running
    due = state.next_due == k if running is None else running & (state.next_due == k)
    n = len(state)
    r, v, nav, cmem = state.r_lvlh_m, state.v_lvlh_mps, state.nav, state.ctrl
    mode, next_due, safety = state.mode, state.next_due, state.passive_safety
    fuel_l1, fuel_l2, n_burns, n_dropouts = state.fuel_l1_mps, state.fuel_l2_mps, state.n_burns, state.n_dropouts
    sel = None
    if due.any():
        sel = _ALL if due.all() else np.flatnonzero(due)
        r_d, v_d, k_d = r[sel], v[sel], k[sel]
        if state.params:
            parts = model.components(_take(state.params, sel))
            sensor, thruster, imu = parts["sensor"], parts["thruster"], parts["imu"]
        else:
            sensor, thruster, imu = model.sensor, prof.thruster, prof.imu
        meas = sensor.measure(r_d, v_d, Stream(state.keys["sensor"][sel]), k_d)
        nav_d = model.navigator.sense(_take(nav, sel), meas)
        plan = r_d.copy() if getattr(ctrl, "needs_planning_fix", False) else None
        nav_now, mem_d = model.navigator.state(nav_d, k_d * dt, k_d, plan), _take(cmem, sel)
        if commands.is_user(ctrl):  # read-only inputs, the Command checked value by value
            cmd = commands.call_user(ctrl, nav_now, mem_d, state.trial_id[sel], k_d)
        else:
            cmd = ctrl.command(nav_now, mem_d)
            commands.check_shape(cmd, r_d.shape[0])
        v_new, dv_d = thruster.actuate(v_d, nav_d["v_mps"], cmd.v_des_lvlh_mps, cmd.fire,
                                       Stream(state.keys["thruster"][sel]), k_d)
        dv_rep = imu.report(dv_d, _take(state.imu, sel), Stream(state.keys["imu"][sel]), k_d)
        nav_d = model.navigator.burn(nav_d, dv_rep)
        dv_l1 = l1(dv_d)
        v = _scatter(v, sel, v_new)
        nav = _scatter_dict(nav, sel, nav_d)
        if cmd.memory is not None:
            cmem = _scatter_dict(cmem, sel, cmd.memory)
        mode = _scatter(mode, sel, np.asarray(cmd.mode, np.int8))
        next_due = _scatter(next_due, sel, k_d + np.maximum(np.asarray(cmd.hold_steps, np.int64), 1))
        fuel_l1 = _scatter(fuel_l1, sel, fuel_l1[sel] + dv_l1)
        fuel_l2 = _scatter(fuel_l2, sel, fuel_l2[sel] + l2(dv_d))
        n_burns = _scatter(n_burns, sel, n_burns[sel] + (dv_l1 > 0.0))
        n_dropouts = _scatter(n_dropouts, sel, n_dropouts[sel] + ~meas.valid)
        if model.passive_safety_on:  # from the true state after the burn
            safety = _scatter(safety, sel, _passive_check(model, state, sel, k_d, r_d, v_new))
        tel = Telemetry(k, r, v, nav["x_m"], nav["v_mps"], mode, n, sel, dv_d, meas)
    else:
        tel = Telemetry(k, r, v, nav["x_m"], nav["v_mps"], mode, n)

    # ---- truth: propagate; GNC: predict the estimate and dead-reckon the velocity (physical),
    # or dead-reckon only the trials whose sensor is blind (paper)
    prop = model.propagator
    if state.params and prop.kind != "cw":  # per-trial values of its settings (density, ballistic coefficients)
        prop = model.components(state.params)["propagator"]
    r_next, v_next, truth_next = prop.advance(r, v, state.truth)
    nav_next = model.navigator.coast(nav) if prof.frozen_velocity else model.navigator.propagate(nav)
    if running is None:
        k_next = k + 1
    else:  # finished trials stay as they were
        col = running[:, None]
        r_next, v_next = np.where(col, r_next, r), np.where(col, v_next, v)
        nav_next = {key: np.where(running.reshape((-1,) + (1,) * (a.ndim - 1)), a, nav[key]) for key, a in nav_next.items()}
        truth_next = {key: np.where(col, a, state.truth[key]) for key, a in truth_next.items()}
        k_next = np.where(running, k + 1, k)
    outcome, collision, closest, closest_step, vmax_near, n_cone = _after_step(
        model, k_next, next_due, r_next, v_next, running, state.outcome, state.collision, state.closest_m,
        state.closest_step, state.vmax_near_mps, state.n_cone_violations)
    return State(
        trial_id=state.trial_id, step=k_next, r_lvlh_m=r_next, v_lvlh_mps=v_next, nav=nav_next,
        ctrl=cmem, imu=state.imu, keys=state.keys, next_due=next_due, mode=mode, fuel_l1_mps=fuel_l1,
        fuel_l2_mps=fuel_l2, n_burns=n_burns, n_dropouts=n_dropouts, outcome=outcome, collision=collision,
        params=state.params, closest_m=closest, closest_step=closest_step, vmax_near_mps=vmax_near,
        n_cone_violations=n_cone, passive_safety=safety, truth=truth_next, telemetry=tel,
    )


def metrics(model: Model, state: State) -> dict[str, np.ndarray]:
    """The per-trial metrics (`METRICS`) of a state, evaluated on its current truth."""
    d = state.r_lvlh_m - model.port_lvlh_m
    safety = state.passive_safety
    lat = [i for i in range(3) if i != int(np.argmax(np.abs(model.port_lvlh_m)))]  # the paper's "distance": lateral miss
    return {
        "time_s": state.step * model.dt_s,
        "fuel_l1_mps": state.fuel_l1_mps,
        "fuel_l2_mps": state.fuel_l2_mps,
        "propellant_kg": propellant_kg(state.fuel_l1_mps, model.profile.isp_s, model.profile.chaser_mass_kg),
        "miss_l2_m": l2(d),
        "miss_yz_l1_m": np.abs(d[:, lat[0]]) + np.abs(d[:, lat[1]]),
        "contact_speed_l2_mps": l2(state.v_lvlh_mps),
        "contact_speed_l1_mps": l1(state.v_lvlh_mps),
        "n_burns": state.n_burns,
        "n_dropouts": state.n_dropouts,
        "n_steps": state.step,
        "closest_approach_m": state.closest_m,
        "t_closest_s": state.closest_step * model.dt_s,
        "max_speed_within_1m_mps": state.vmax_near_mps,
        "n_cone_violations": state.n_cone_violations,
        "n_unsafe_steps": unsafe_steps(state.step, safety[:, 0], safety[:, 1]),
        "t_first_unsafe_s": np.where(safety[:, 2] >= 0, safety[:, 2] * model.dt_s, -1.0),
    }
