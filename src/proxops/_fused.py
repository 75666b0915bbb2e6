"""Whole trials of the built-in models in one compiled loop per trial.

Where every part of a configuration declares the model this loop runs for it (``fused_part``,
`part`: the exact, laser or lidar sensor; no filter, the per-axis Kalman filter or the CW Kalman
filter; the paper or physical thrusters; the perfect or MEMS IMU; the CW truth or truth beyond
it, `proxops.models.orbits`), with settings that are
numbers or per-trial values of the dispersible ones, with any of the six built-in
controllers or a user's controller written as a kernel (`proxops.gnc.controllers.kernel`; its
memory in the loop either way) and navigation without the camera's velocity
check, `run` advances each trial from its state to its outcome in one numba loop instead of one
`proxops.sim.step` call per time step: sense, estimate, command, actuate, report,
propagate, diagnostics, capture, collision and the time limit, each the per-trial
function of `proxops.models` the step calls too.

Quiet coasts: between a controller's calls (all but the reactive ones hold for several
steps) a trial only propagates. Where a
coast can decide nothing but the closest approach before its last step (it stays farther
from the port than every test that reads the distance, outside the keep-out sphere, and
its distance to the port moves one way, so the least distance is the first or the last
step's; `_nb.quiet` proves this from the step map's norms, `proxops.sim.Model.coast_bounds`),
its steps but the last propagate in a tight loop with no test between them, and the last
step is decided as any other. The arithmetic of each step is unchanged, so the bits are too.

Equality with the step loop (`tests/test_kernels.py`): the same bits, for every controller
and every route (every operation is IEEE arithmetic, a square root, or the C library's sine,
cosine, power and exponential, which the per-trial functions call on every route, numba's or
plain Python's).

Either way a trial gives the same bits alone, in any batch, chunk or worker.
"""

from __future__ import annotations

import os

import numpy as np

from proxops import _aot, _jit
from proxops._records import Controller, Recording, Scene, Trials, Truth
from proxops.gnc.cw_kalman import CWKalman
from proxops.gnc.estimators import RandomWalkKalman
from proxops.models import controllers, estimators, orbits


def part(component):
    """``(kind, settings)`` of `component` on this route, where its own class declares it (``fused_part``): the
    kind of model `_nb.fused` runs for it and the numbers it runs with (per-trial columns of dispersed ones).
    None where there is no declaration: a subclass that changes the model inherits none."""
    declare = type(component).__dict__.get("fused_part")
    return None if declare is None else declare(component)


def _numbers(settings) -> bool:
    return all(isinstance(x, (int, float)) for x in settings)


def eligible(model, state) -> bool:
    """True where `run` can advance this model's trials and numba can run: every part (the truth propagator
    included) declares its fused model (`part`) with settings that are numbers, and navigation has no velocity
    check (the camera's)."""
    ctl = part(model.controller)  # (kind, settings, memory keys)
    if ctl is None or set(state.ctrl) != set(ctl[2]) or sum(
            int(np.prod(np.shape(state.ctrl[key])[1:], dtype=np.int64)) for key in ctl[2]) > MEMORY_COLUMNS:
        return False
    parts = [part(c) for c in (model.sensor, model.navigator.estimator, model.profile.thruster, model.profile.imu,
                               model.propagator)]
    if any(p is None or not _numbers(p[1]) for p in parts):
        return False
    if getattr(model.navigator, "check", None) is not None:  # navigation's velocity check (camera sensors)
        return False
    if ctl[0] == controllers.USER:  # a user's kernel: numba's JIT, which compiled it
        return model.controller.compiled is not None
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


MEMORY_COLUMNS, SETTINGS_SIZE = controllers.MEMORY_COLUMNS, controllers.SETTINGS_SIZE
"""The most memory columns a fused controller keeps (`proxops._records.Trials.cmem`) and settings it packs."""

_STEPPING = (controllers.REACTIVE, controllers.REACTIVE_AXIS)
"""Controllers due at every step: compiled without the quiet-coast test, which they would never pass."""


def run(model, state, record=None, recorder=None, parallel: bool = False, jumps: bool = True):
    """Every running trial of `state` advanced to its outcome (a new State; check `eligible` first).

    `record` (n,) bool: the trials whose every step goes to `recorder` (a `proxops.trajectory.Recorder`),
    row for row what `proxops.sim.step`'s telemetry holds (check `can_record` first).
    `parallel`: spread a batch of `PARALLEL_MIN_TRIALS` or more over `_threads()` threads (numba's, or Python's
    with the ahead-of-time build: the same bits).
    `jumps`: where nothing but the closest approach can be decided inside an unrecorded trial's coast between
    its controller's calls (it stays far from the port and the keep-out sphere and its distance to the port
    moves one way: `_nb.quiet`, with `Model.coast_bounds`), propagate the coast's steps without deciding
    anything between them (CW truth only: the bounds are its step map's). The same bits either way; False checks
    every step."""
    parts = model.components(state.params)  # per-trial values of dispersed settings as (n, 1) columns
    sensor, est, th, imu = parts["sensor"], model.navigator.estimator, parts["thruster"], parts["imu"]
    n = len(state)
    idx = np.flatnonzero(state.outcome == 0)
    kind, values, keys = part(model.controller)
    tr = _trials(state, keys)
    cw_kalman = type(est) is CWKalman
    cov = np.array(state.nav["cov_rv"], np.float64, order="C", copy=True) if cw_kalman else np.zeros((1, 6, 6))
    # each part's kind and settings as `_nb.fused` reads them (a kind of 1: the laser, the paper thrusters,
    # the MEMS IMU)
    sens, thp, imup = (_table(n, float(k), *settings) for k, settings in map(part, (sensor, th, imu)))
    padded = np.zeros(SETTINGS_SIZE)
    padded[: len(values)] = values
    truth = _truth(parts["propagator"], state)
    sc = Scene(model.propagator._phi_t if truth.kind == orbits.CW else np.eye(6), model.navigator._phi_t,
               model.port_lvlh_m, model.docking_axis, *model.decisions, model.drift_map)
    rec = _recording(model, state, record)
    quiet = jumps and kind not in _STEPPING and truth.kind == orbits.CW
    rest = (tr, sc, truth, sens, _estimator(est, cov), thp, imup, Controller(int(kind), padded), rec,
            model.coast_bounds if quiet else None)
    threads = _threads() if parallel and idx.size >= PARALLEL_MIN_TRIALS else 1
    if kind == controllers.USER:  # a user's kernel in place of the built-in controller (numba's JIT)
        from proxops import _nb

        user = model.controller.compiled
        if threads == 1:
            _nb.fused_kernel(user, idx, *rest)
        else:
            _nb.fused_kernel_parallel(threads * PARTS_PER_THREAD, user, idx, *rest)
        return _finish(model, state, tr, truth, keys, cov if cw_kalman else None, rec, recorder)
    kernel = _kernel.numba_impl()
    if threads == 1:
        kernel(idx, *rest)
    elif not isinstance(kernel, _aot.Function):  # numba's JIT kernel: numba's threads
        from proxops import _nb

        _nb.fused_parallel(threads * PARTS_PER_THREAD, idx, *rest)
    else:  # the ahead-of-time build: no numba threads without numba
        _on_threads(kernel, threads, idx, rest)
    return _finish(model, state, tr, truth, keys, cov if cw_kalman else None, rec, recorder)


def _finish(model, state, tr, truth, keys, cov, rec, recorder):
    """The recorded trials' rows to `recorder`, and the advanced State (`cov`: the CW filter's, or None)."""
    for i in np.flatnonzero(rec.slot >= 0).tolist():
        b = rec.buf[rec.slot[i], : rec.rows[rec.slot[i]]]
        recorder.add(_Rows(b), np.full(b.shape[0], state.trial_id[i]), np.ones(b.shape[0], bool))
    memory = state.truth if truth.kind == orbits.CW else {"target_eci": truth.target}
    return _state(state, tr, memory, keys, cov, type(model.navigator.estimator) is RandomWalkKalman)


def _trials(state, keys) -> Trials:
    """A copy of `state`'s arrays as `Trials` (the controller's memory `keys` as float columns)."""
    n, nav = len(state), state.nav
    cmem = np.zeros((n, MEMORY_COLUMNS))
    if keys:
        columns = np.column_stack([np.reshape(state.ctrl[key], (n, -1)) for key in keys]).astype(np.float64)
        cmem[:, : columns.shape[1]] = columns
    mems = "imu_scale" in state.imu
    return Trials(
        state.r_lvlh_m.copy(), state.v_lvlh_mps.copy(), nav["x_m"].copy(), nav["v_mps"].copy(), nav["prior_m"].copy(),
        nav["started"].copy(), nav["blind"].copy(), nav["p_m2"].copy() if "p_m2" in nav else np.zeros((n, 3)),
        state.step.copy(), state.next_due.copy(), state.mode.copy(), state.fuel_l1_mps.copy(), state.fuel_l2_mps.copy(),
        state.n_burns.copy(), state.n_dropouts.copy(), state.outcome.copy(), state.collision.copy(),
        state.closest_m.copy(), state.closest_step.copy(), state.vmax_near_mps.copy(), state.n_cone_violations.copy(),
        state.imu["imu_scale"] if mems else np.zeros((n, 3)), state.imu["imu_bias_mps2"] if mems else np.zeros((n, 3)),
        state.keys["sensor"], state.keys["thruster"], state.keys["imu"], cmem, state.passive_safety.copy())


def _truth(propagator, state) -> Truth:
    """The truth's record for `_nb.fused` (`proxops._records.Truth`) of `propagator` (its settings per trial where
    dispersed), with a copy of `state`'s target states, which the kernel advances in place."""
    kind, settings = part(propagator)
    if kind == orbits.CW:
        return Truth(int(kind), 0.0, 0, 1.0, 1, np.zeros((0, 6)), np.zeros((1, 3)))
    j2, atmosphere, h, n_sub, *table = settings
    return Truth(int(kind), float(j2), int(atmosphere), float(h), int(n_sub),
                 np.array(state.truth["target_eci"], np.float64, order="C", copy=True), _table(len(state), *table))


def _state(state, tr: Trials, truth: dict, keys, cov, random_walk: bool):
    """The State of the advanced `tr` and truth memory `truth` (the controller's memory back in its own shapes and
    types)."""
    from proxops.sim.state import State

    nav = {**state.nav, "x_m": tr.x, "v_mps": tr.nv, "prior_m": tr.prior, "started": tr.started, "blind": tr.blind}
    if random_walk:
        nav["p_m2"] = tr.p_m2
    if cov is not None:
        nav["cov_rv"] = cov
    ctrl, c = dict(state.ctrl), 0
    for key in keys:
        old = np.asarray(state.ctrl[key])
        width = int(np.prod(old.shape[1:], dtype=np.int64))
        ctrl[key] = tr.cmem[:, c: c + width].reshape(old.shape).astype(old.dtype)
        c += width
    return State(
        trial_id=state.trial_id, step=tr.k, r_lvlh_m=tr.r, v_lvlh_mps=tr.v, nav=nav, ctrl=ctrl, imu=state.imu,
        keys=state.keys, next_due=tr.next_due, mode=tr.mode, fuel_l1_mps=tr.fuel1, fuel_l2_mps=tr.fuel2,
        n_burns=tr.burns, n_dropouts=tr.drops, outcome=tr.outcome, collision=tr.collision, params=state.params,
        closest_m=tr.closest, closest_step=tr.closest_step, vmax_near_mps=tr.vmax, n_cone_violations=tr.n_cone,
        passive_safety=tr.safety, truth=truth,
    )


def _recording(model, state, record) -> Recording:
    """The telemetry buffer of the trials `record` selects (none: an empty one)."""
    n = len(state)
    slot = np.full(n, -1, np.int64)
    if record is not None and record.any():
        slot[record] = np.arange(int(record.sum()))
        buf = np.empty((int(record.sum()), model.max_steps - int(state.step.min()) + 1, 21))
    else:
        buf = np.empty((0, 1, 21))
    return Recording(slot, buf, np.zeros(buf.shape[0], np.int64))


def _estimator(est, cov) -> estimators.Estimator:
    """The estimator's record for `_nb.fused` (`proxops.models.estimators.Estimator`), with the CW filter's
    transition and covariances `cov` (n, 6, 6), which the kernel updates in place."""
    kind, (q, r, p0, reported, accel, scale_error, bias, vrw2) = part(est)
    cw_kalman = kind == estimators.CW_KALMAN
    phi = est.phi if cw_kalman else np.eye(6)
    noise = cw_kalman and est.accel_psd_m2_per_s3 > 0.0
    return estimators.Estimator(int(kind), float(q), float(r), float(p0), bool(reported), float(accel),
                                float(scale_error), float(bias), float(vrw2), np.ascontiguousarray(phi, np.float64),
                                bool(noise), np.ascontiguousarray(est.q if noise else np.zeros((6, 6)), np.float64), cov)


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
