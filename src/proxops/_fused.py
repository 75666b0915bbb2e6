"""Whole trials of the built-in models in one compiled loop per trial.

Where every part of a configuration is one of proxops's own models, with scalar settings
or per-trial values of the dispersible ones (the deliberative or reactive controller; the
exact or laser sensor; no filter or the per-axis Kalman filter; the paper or physical
thrusters; the perfect or MEMS IMU; navigation without the camera's velocity check),
`run` advances each trial from its state to its outcome in one numba loop instead of one
`proxops.sim.step` call per time step: sense, estimate, command, actuate, report,
propagate, diagnostics, capture, collision and the time limit, each the per-trial
function of `proxops.models` the step calls too.

Quiet coasts: between a deliberative controller's calls a trial only propagates. Where a
coast can decide nothing but the closest approach before its last step (it stays farther
from the port than every test that reads the distance, outside the keep-out sphere, and
its distance to the port moves one way, so the least distance is the first or the last
step's; `_nb.quiet` proves this from the step map's norms, `proxops.sim.Model.coast_bounds`),
its steps but the last propagate in a tight loop with no test between them, and the last
step is decided as any other. The arithmetic of each step is unchanged, so the bits are too.

Equality with the step loop (`tests/test_kernels.py`):

- deliberative: the same bits (every operation is IEEE arithmetic, a square root, or
  the C library's sine and cosine, which numpy's float64 ones are too);
- reactive: the same bits too; its weights take a power and an exponential, which the
  step loop computes with the C library's routines wherever numba runs
  (`proxops._rows.pow_exp`), as this loop does. With ``PROXOPS_NUMBA=0`` numpy's own
  vectorised routines differ from those by at most 1 ulp on a few per cent of
  arguments, and a reactive trial then agrees to 1e-9 relative (tested), not to the bit.

Either way a trial gives the same bits alone, in any batch, chunk or worker.
"""

from __future__ import annotations

import os

import numpy as np

from proxops import _aot, _jit
from proxops.gnc.controllers.deliberative import Deliberative
from proxops.gnc.controllers.reactive import Reactive
from proxops.gnc.estimators import PassThrough, RandomWalkKalman
from proxops.truth.imu import MemsIMU, PerfectIMU
from proxops.truth.sensors import ExactSensor, LaserSensor
from proxops.truth.thrusters import PaperThruster, PhysicalThruster
from proxops.units import IN_M

_DELIBERATIVE, _REACTIVE = 0, 1

FUSED_CONTROLLERS = (Deliberative, Reactive)
"""The controllers `run` takes."""


def _scalars(obj, names) -> bool:
    return all(isinstance(getattr(obj, f), (int, float)) and not isinstance(getattr(obj, f), bool) for f in names)


def eligible(model, state) -> bool:
    """True where `run` can advance this model's trials (every part built in, with scalar settings or per-trial
    values of the dispersible ones, navigation without filter hooks) and numba can run."""
    prof, ctl = model.profile, model.controller
    if model.propagator.kind != "cw" or state.ctrl or type(ctl) not in FUSED_CONTROLLERS:
        return False
    if type(ctl) is Deliberative and not (ctl.params.plan_from_fix or ctl.params.approach_speed_mps is not None):
        return False
    sensor, est, th, imu = model.sensor, model.navigator.estimator, prof.thruster, prof.imu
    if not ((type(sensor) is ExactSensor) or (type(sensor) is LaserSensor
                                               and _scalars(sensor, ("abs_error_m", "rel_error", "dropout_prob")))):
        return False
    if not (type(est) is PassThrough or (type(est) is RandomWalkKalman and _scalars(est, ("q_m2", "r_m2", "p0_m2")))):
        return False
    if model.navigator._predict is not None or model.navigator._burn is not None:
        return False
    if getattr(model.navigator, "check", None) is not None:  # navigation's velocity check (camera sensors)
        return False
    if not ((type(th) is PaperThruster and _scalars(th, ("min_speed_mps", "rel_error", "abs_error_mps", "max_speed_l1_mps")))
            or (type(th) is PhysicalThruster
                and _scalars(th, ("min_impulse_mps", "rel_error", "abs_error_mps", "max_dv_per_burn_mps")))):
        return False
    if not (type(imu) is PerfectIMU or (type(imu) is MemsIMU and _scalars(imu, ("vrw_mps_per_sqrt_s", "thrust_accel_mps2")))):
        return False
    return _kernel.numba_impl() is not None


RECORD_BYTES = 512 * 2**20
"""The most memory `run` takes for the telemetry of recorded trials (more: record them step by step)."""


def can_record(model, state, mask) -> bool:
    """True where `run` can keep every step of the trials `mask` selects within `RECORD_BYTES`."""
    return int(mask.sum()) * (model.max_steps - int(state.step.min()) + 1) * 21 * 8 <= RECORD_BYTES


PARALLEL_MIN_TRIALS = 256
"""The smallest batch `run` spreads over threads when asked to (below it, starting them does not pay)."""

PARTS_PER_THREAD = 8
"""Shares of the batch per thread (trials differ in length: more, smaller shares even the threads' loads)."""


def run(model, state, record=None, recorder=None, parallel: bool = False, jumps: bool = True):
    """Every running trial of `state` advanced to its outcome (a new State; check `eligible` first).

    `record` (n,) bool: the trials whose every step goes to `recorder` (a `proxops.trajectory.Recorder`),
    row for row what `proxops.sim.step`'s telemetry holds (check `can_record` first).
    `parallel`: spread a batch of `PARALLEL_MIN_TRIALS` or more over `_threads()` threads (numba's, or Python's
    with the ahead-of-time build: the same bits).
    `jumps`: where nothing but the closest approach can be decided inside an unrecorded deliberative trial's
    coast (it stays far from the port and the keep-out sphere and its distance to the port moves one way:
    `_nb.quiet`, with `Model.coast_bounds`), propagate the coast's steps without deciding anything between
    them. The same bits either way; False checks every step (a reactive trial is due at every step)."""
    from proxops.sim.state import State

    prof, ctl, nav = model.profile, model.controller, state.nav
    parts = model.components(state.params)  # per-trial values of dispersed settings as (n, 1) columns
    sensor, est, th, imu = parts["sensor"], model.navigator.estimator, parts["thruster"], parts["imu"]
    n = len(state)
    idx = np.flatnonzero(state.outcome == 0)
    r, v = state.r_lvlh_m.copy(), state.v_lvlh_mps.copy()
    x, nv, prior = nav["x_m"].copy(), nav["v_mps"].copy(), nav["prior_m"].copy()
    started, blind = nav["started"].copy(), nav["blind"].copy()
    kalman = type(est) is RandomWalkKalman
    p_m2 = nav["p_m2"].copy() if kalman else np.zeros((n, 3))
    k, next_due, mode = state.step.copy(), state.next_due.copy(), state.mode.copy()
    fuel1, fuel2, burns, drops = state.fuel_l1_mps.copy(), state.fuel_l2_mps.copy(), state.n_burns.copy(), state.n_dropouts.copy()
    outcome, collision = state.outcome.copy(), state.collision.copy()
    closest, closest_step = state.closest_m.copy(), state.closest_step.copy()
    vmax, n_cone = state.vmax_near_mps.copy(), state.n_cone_violations.copy()
    mems = type(imu) is MemsIMU
    imu_scale = state.imu["imu_scale"] if mems else np.zeros((n, 3))
    imu_bias = state.imu["imu_bias_mps2"] if mems else np.zeros((n, 3))
    laser = type(sensor) is LaserSensor
    # sensor: kind (0 exact, 1 laser), abs error, rel error, dropout probability
    sens = _table(n, 1.0 if laser else 0.0, sensor.abs_error_m if laser else 0.0, sensor.rel_error if laser else 0.0,
                  sensor.dropout_prob if laser else 0.0)
    # estimator: kind (0 none, 1 kalman), q, r, p0, reported sigma
    estp = np.array([1.0 if kalman else 0.0, est.q_m2 if kalman else 0.0, est.r_m2 if kalman else 0.0,
                     est.p0_m2 if kalman else 0.0, 1.0 if kalman and est.use_reported_sigma else 0.0])
    paper_th = type(th) is PaperThruster
    thp = _table(n, 1.0 if paper_th else 0.0, th.min_speed_mps if paper_th else th.min_impulse_mps, th.rel_error,
                 th.abs_error_mps, th.max_speed_l1_mps if paper_th else th.max_dv_per_burn_mps)
    imup = _table(n, 1.0 if mems else 0.0, imu.thrust_accel_mps2 if mems else 1.0, imu.vrw_mps_per_sqrt_s if mems else 0.0)
    ax, lat1, lat2 = ((int(np.argmax(np.abs(ctl.ctx.port_lvlh_m))),) * 3)
    if type(ctl) is Reactive:
        kind = _REACTIVE
        ax, lat1, lat2 = ctl.axes
        rp = ctl.params
        g_scale = (rp.sigma_in**2) if rp.gaussian_as_coded else (2.0 * rp.sigma_in**2)
        ctlp = np.array([rp.a, rp.b, g_scale, 1.0 if rp.gaussian_as_coded else 0.0, rp.unit_speed_mps, IN_M,
                         0.0, 0.0, 0.0, 0.0, 0.0])
        holds = np.ones(3, np.int64)
    else:
        kind = _DELIBERATIVE
        dp = ctl.params
        tol = 1.0 + 1e-9
        ctlp = np.array([dp.final_approach_m * tol, dp.closing_m * tol, dp.burn_time_s[0], dp.burn_time_s[1],
                         dp.burn_time_s[2], 1.0 if dp.plan_from_fix else 0.0,
                         0.0 if dp.approach_speed_mps is None else dp.approach_speed_mps, 0.0, 0.0, 0.0, 0.0])
        holds = np.asarray(ctl.hold_steps, np.int64)
    slot = np.full(n, -1, np.int64)
    if record is not None and record.any():
        slot[record] = np.arange(int(record.sum()))
        buf = np.empty((int(record.sum()), model.max_steps - int(state.step.min()) + 1, 21))
    else:
        buf = np.empty((0, 1, 21))
    rows = np.zeros(buf.shape[0], np.int64)
    rest = (kind, ax, lat1, lat2, r, v, x, nv, prior, started, blind, p_m2, k, next_due, mode, fuel1, fuel2, burns, drops,
            outcome, collision, closest, closest_step, vmax, n_cone, imu_scale, imu_bias, state.keys["sensor"],
            state.keys["thruster"], state.keys["imu"], model.propagator._phi_t, model.navigator._phi_t, model.port_lvlh_m,
            model.docking_axis, float(prof.n_radps), sens, estp, thp, imup, ctlp, holds, *model.decisions, slot, buf, rows, model.coast_bounds if jumps and kind == _DELIBERATIVE else None)
    threads = _threads() if parallel and idx.size >= PARALLEL_MIN_TRIALS else 1
    kernel = _kernel.numba_impl()
    if threads == 1:
        kernel(idx, *rest)
    elif not isinstance(kernel, _aot.Function):  # numba's JIT kernel: numba's threads
        from proxops import _nb

        _nb.fused_parallel(threads * PARTS_PER_THREAD, idx, *rest)
    else:  # the ahead-of-time build: no numba threads without numba
        _on_threads(kernel, threads, idx, rest)
    for i in np.flatnonzero(slot >= 0).tolist():
        b = buf[slot[i], : rows[slot[i]]]
        recorder.add(_Rows(b), np.full(b.shape[0], state.trial_id[i]), np.ones(b.shape[0], bool))
    new_nav = {**nav, "x_m": x, "v_mps": nv, "prior_m": prior, "started": started, "blind": blind}
    if kalman:
        new_nav["p_m2"] = p_m2
    return State(
        trial_id=state.trial_id, step=k, r_lvlh_m=r, v_lvlh_mps=v, nav=new_nav, ctrl=state.ctrl, imu=state.imu,
        keys=state.keys, next_due=next_due, mode=mode, fuel_l1_mps=fuel1, fuel_l2_mps=fuel2, n_burns=burns,
        n_dropouts=drops, outcome=outcome, collision=collision, params=state.params, closest_m=closest,
        closest_step=closest_step, vmax_near_mps=vmax, n_cone_violations=n_cone,
    )


def _table(n: int, *settings) -> np.ndarray:
    """A component's settings as the rows `_nb.fused` reads: (1, k) where every setting holds for all trials, else
    (n, k), one row per trial (a dispersed setting is an (n, 1) column, `proxops.params.trial_components`)."""
    if not any(np.ndim(x) for x in settings):
        return np.array([settings], np.float64)
    return np.column_stack([np.broadcast_to(np.reshape(np.asarray(x, np.float64), -1), (n,)) for x in settings])


class _Rows:
    """A recorded trial's telemetry rows from the kernel's buffer, as `proxops.sim.Telemetry` names them."""

    def __init__(self, b):
        self.step, self.r_lvlh_m, self.v_lvlh_mps = b[:, 0].astype(np.int64), b[:, 1:4], b[:, 4:7]
        self.est_r_lvlh_m, self.est_v_lvlh_mps, self.dv_lvlh_mps = b[:, 7:10], b[:, 10:13], b[:, 13:16]
        self.mode, self.meas_lvlh_m, self.dropout = b[:, 16].astype(np.int8), b[:, 17:20], b[:, 20].astype(np.int8)
        d = np.abs(self.dv_lvlh_mps)
        self.fire = (d[:, 0] + d[:, 1]) + d[:, 2] > 0.0


_kernel = _jit.select(None, lambda: _jit.compiled("fused"), aot=True)


def _threads() -> int:
    """The threads a parallel batch uses: numba's count once numba is loaded, else ``NUMBA_NUM_THREADS``, else
    the cores this process may run on (numba's default)."""
    if _jit._numba:
        return int(_jit._numba.get_num_threads())
    if os.environ.get("NUMBA_NUM_THREADS", "").isdigit():
        return max(1, int(os.environ["NUMBA_NUM_THREADS"]))
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _on_threads(kernel, threads: int, idx, rest) -> None:
    """`kernel(share, *rest)` on `threads` Python threads, over `threads * PARTS_PER_THREAD` contiguous shares of
    `idx`: the ahead-of-time kernel releases the GIL, and a trial's arithmetic is its own (every array row it
    touches is its own), so the bits are those of one call over all of them (as `proxops._nb.fused_parallel`)."""
    from concurrent.futures import ThreadPoolExecutor

    parts, m = threads * PARTS_PER_THREAD, idx.size
    shares = [idx[m * c // parts: m * (c + 1) // parts] for c in range(parts)]
    with ThreadPoolExecutor(threads, thread_name_prefix="proxops-fused") as pool:
        for _ in pool.map(lambda share: kernel(share, *rest), shares):
            pass
