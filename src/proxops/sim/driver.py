"""Running a batch of trials to their outcomes (`simulate`): a driver over `step` and the compiled routes."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from proxops import _jit
from proxops.sim.config import RunConfig
from proxops.sim.model import Model
from proxops.sim.outcomes import _RUNNING, COUNT_METRICS, METRICS
from proxops.sim.routes import can_coast, coast
from proxops.sim.step import init_state, metrics, step


@dataclass
class TrialResults:
    """Outcome, metrics and final truth state per trial (arrays of length n_trials)."""

    trial_id: np.ndarray
    """(n,) int: the trial ids."""
    outcome: np.ndarray
    """(n,) int8: each trial's `Outcome` code."""
    collision: np.ndarray
    """`Collision` code per trial (0 unless the outcome is COLLISION)."""
    metrics: dict[str, np.ndarray]
    """Each of `METRICS` by name, (n,) per trial, in SI units (the unit is in the name)."""
    r_final_lvlh_m: np.ndarray
    """(n, 3): true position at the end of each trial, LVLH, m."""
    v_final_lvlh_mps: np.ndarray
    """(n, 3): true velocity at the end of each trial, LVLH, m/s."""
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)
    """With ``record``: every step of the recorded trials as columns (`proxops.trajectory.COLUMNS`); else None."""
    mode_names: tuple[str, ...] = ()
    """The names of the controller's mode codes (the trajectory's ``mode`` column holds these names)."""

    def __len__(self) -> int:
        return self.trial_id.size


def simulate(cfg: RunConfig, r0_lvlh_m, v0_lvlh_mps=None, *, seed: int = 0, trial_ids=None, draw_ids=None, params=None,
             record: bool | np.ndarray = False, progress=None, sensor=None, controller=None,
             coast_jumps: bool = True, fused: bool = True, parallel: bool = True) -> TrialResults:
    """Run a batch of trials to their outcomes (a driver over `step`).

    Parameters
    ----------
    cfg : RunConfig
    r0_lvlh_m, v0_lvlh_mps : (n_trials, 3)
        Initial truth state, m and m/s (velocity zero if omitted).
    seed : int
        Study seed; with `trial_ids` it fixes every random draw of every trial.
    trial_ids : (n_trials,) int, default 0..n-1
    draw_ids : (n_trials,) int, default `trial_ids`
        Keys of the random draws (equal draw ids: equal noise; see `init_state`).
    params : {name: (n_trials,) array}, optional
        Per-trial model parameter values (`proxops.params`).
    record : bool or (n_trials,) bool mask
        Keep every step of every trial (True) or of the trials the mask selects
        (`TrialResults.trajectory`, columns as in `proxops.trajectory.COLUMNS`).
    progress : callable(steps_done, max_steps, n_active) or None
    sensor, controller : objects to use instead of the ones `cfg` names (your own models).
    coast_jumps : bool
        Advance the trials whose controller is waiting in one compiled loop each (`coast`) instead of
        one `step` call per time step; the results are the same bits. Used where `can_coast` holds,
        for batches that run the numba kernels (`proxops._jit`); recorded trials step.
        False: the per-step loop throughout (the reference the tests compare against).
    fused : bool
        Run whole trials of the built-in models in one compiled loop each (`proxops._fused`) where
        every part is built in and no parameter varies per trial (recorded trials too: the loop
        writes their telemetry rows); the same bits as the per-step loop.
    parallel : bool
        Spread a fused batch of `proxops._fused.PARALLEL_MIN_TRIALS` trials or more over threads
        (``NUMBA_NUM_THREADS``, default every core: numba's, or Python's with the kernels built ahead
        of time by ``proxops compile``); the same bits. A study's chunks pass False: its
        executor already runs one chunk per core.
    """
    from proxops.trajectory import Recorder

    model = Model.build(cfg, sensor=sensor, controller=controller)
    s = init_state(model, r0_lvlh_m, v0_lvlh_mps, seed=seed, trial_ids=trial_ids, draw_ids=draw_ids, params=params)
    n, ids = len(s), s.trial_id
    collision = np.zeros(n, np.int8)
    outcome, res = np.zeros(n, np.int8), {m: np.zeros(n, np.int64 if m in COUNT_METRICS else np.float64) for m in METRICS}
    r_final, v_final = np.zeros((n, 3)), np.zeros((n, 3))
    pos = np.arange(n)  # each working row's index in the input batch
    record_mask = np.broadcast_to(np.asarray(record, bool), (n,))
    rec = Recorder(model) if record_mask.any() else None
    # the trials nothing records take the compiled routes; recorded ones step (the same bits either way)
    jumps = coast_jumps and _jit.wants_numba(n) and can_coast(model)
    if fused and _jit.wants_numba(n):
        from proxops import _fused

        if _fused.eligible(model, s):
            if rec is None:
                s = _fused.run(model, s, parallel=parallel)
            elif _fused.can_record(model, s, record_mask):
                s = _fused.run(model, s, record_mask, rec, parallel=parallel)
            elif not record_mask.all():
                free = np.flatnonzero(~record_mask)
                s = s.put(free, _fused.run(model, s.take(free), parallel=parallel))
    reported = -1
    while True:
        if s.outcome.any():  # store the finished trials' results, drop them from the working set
            done = s.outcome != _RUNNING
            idx, fin = pos[done], s.take(done)
            outcome[idx], collision[idx], r_final[idx], v_final[idx] = fin.outcome, fin.collision, fin.r_lvlh_m, fin.v_lvlh_mps
            for m, vals in metrics(model, fin).items():
                res[m][idx] = vals
            if rec is not None:
                rec.add_final(fin, record_mask[idx])
            s, pos = s.take(~done), pos[~done]
        if len(s) == 0:
            break
        if progress is not None and int(s.step.min()) // 100 > reported:
            reported = int(s.step.min()) // 100
            progress(int(s.step.min()), model.max_steps, len(s))
        s = step(model, s)
        if rec is not None:
            rec.add(s.telemetry, s.trial_id, record_mask[pos])
        if jumps:
            s = coast(model, s, None if rec is None else ~record_mask[pos])
    if progress is not None:
        progress(model.max_steps, model.max_steps, 0)
    traj = None if rec is None else rec.columns()
    return TrialResults(ids, outcome, collision, res, r_final, v_final, traj, model.mode_names)
