"""The compiled routes a driver may take besides `step`: whole coasts (`coast`); whole fused trials are
`proxops._fused`'s."""

from __future__ import annotations

import numpy as np

from proxops import _jit
from proxops._jit import select
from proxops._records import Check, Coasting, Scene
from proxops.sim.model import Model
from proxops.sim.outcomes import _RUNNING
from proxops.sim.state import State


def can_coast(model: Model) -> bool:
    """True where `coast` can advance this model's waiting trials: the truth is CW (the compiled coast runs no
    other truth model), navigation propagates only its mean (no estimator with a per-step ``predict``, such as
    cw-kalman's covariance) and numba can run."""
    nav = model.navigator
    return (model.propagator.kind == "cw" and nav._predict is None and _velocity_check(nav) is not False
            and _coast_kernel.numba_impl() is not None)


def _velocity_check(navigator):
    """Navigation's `VelocityCheck` (None where it has none; False where it has one of another kind)."""
    from proxops.gnc import navigation

    check = getattr(navigator, "check", None)
    if check is None:
        return None
    return check if type(check) is getattr(navigation, "VelocityCheck", None) else False


def coast(model: Model, state: State, only: np.ndarray | None = None) -> State:
    """Advance every running trial whose controller is not due to the step it is due at (or its outcome).

    Between its controller's calls a trial only propagates (truth and navigation's mean) and has its
    diagnostics, capture, collision and time limit decided at each step: this runs those steps in one
    compiled loop per trial, with the same arithmetic in the same order as `step`, so the result is
    bit for bit that of calling `step` until the trial is due (`tests/test_coast.py`). Where the rest of
    a coast can decide nothing before its last step (`proxops._nb.quiet`), the steps before the last
    propagate without the tests (not with navigation's velocity check, which runs at every step). Sensors
    and controllers are untouched (they run only when due). Check `can_coast(model)` first. `only`: a
    mask of the trials that may jump (the others are left as they are).
    """
    wait = (state.outcome == _RUNNING) & (state.next_due > state.step)
    if only is not None:
        wait &= only
    if not wait.any():
        return state
    nav = state.nav
    tr = Coasting(state.r_lvlh_m.copy(), state.v_lvlh_mps.copy(), nav["x_m"].copy(), nav["v_mps"].copy(),
                  nav["prior_m"].copy(), nav["started"], nav["blind"], state.step.copy(), state.next_due,
                  state.outcome.copy(), state.collision.copy(), state.closest_m.copy(), state.closest_step.copy(),
                  state.vmax_near_mps.copy(), state.n_cone_violations.copy())
    check = _velocity_check(model.navigator)
    if check is not None:  # its last fix dead-reckoned each step, the blind trials' position corrected by its error
        chk = Check(True, nav["fix_dr_m"].copy(), nav["fix_age"].copy(), nav["v_err_mps"], nav["v_err_p"].copy(),
                    float(check.q_m2ps3 * model.navigator.dt_s))
    else:
        n = len(state)
        chk = Check(False, np.zeros((n, 3)), np.zeros(n, np.int64), np.zeros((n, 3)), np.zeros((n, 3)), 0.0)
    sc = Scene(model.propagator._phi_t, model.navigator._phi_t, model.port_lvlh_m, model.docking_axis,
               *model.decisions, model.drift_map)
    _coast_kernel.numba_impl()(np.flatnonzero(wait), tr, sc, chk, model.coast_bounds)
    r, v, x, nv, prior, k, outcome, collision = tr.r, tr.v, tr.x, tr.nv, tr.prior, tr.k, tr.outcome, tr.collision
    closest, closest_step, vmax, n_cone = tr.closest, tr.closest_step, tr.vmax, tr.n_cone
    nav = {**nav, "x_m": x, "v_mps": nv, "prior_m": prior}
    if check is not None:
        nav.update(fix_dr_m=chk.fix_dr, fix_age=chk.fix_age, v_err_p=chk.v_err_p)
    return State(
        trial_id=state.trial_id, step=k, r_lvlh_m=r, v_lvlh_mps=v, nav=nav, ctrl=state.ctrl, imu=state.imu,
        keys=state.keys, next_due=state.next_due, mode=state.mode, fuel_l1_mps=state.fuel_l1_mps,
        fuel_l2_mps=state.fuel_l2_mps, n_burns=state.n_burns, n_dropouts=state.n_dropouts, outcome=outcome,
        collision=collision, params=state.params, closest_m=closest, closest_step=closest_step, vmax_near_mps=vmax,
        n_cone_violations=n_cone, passive_safety=state.passive_safety, truth=state.truth,
    )


_coast_kernel = select(None, lambda: _jit.compiled("coast"), aot=True)
