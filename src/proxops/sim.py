"""The batched trial loop: sense -> estimate -> command -> actuate -> propagate.

All trials of a batch advance together as arrays shaped (n_trials, ...); a trial
is called by its controller when its own hold time expires (a mask), finished
trials are frozen with an outcome code and dropped from the working set.
The truth side (state, thrusters, sensors) and the GNC side (navigation and
controller memory) meet only through `MeasurementBatch`, `NavState` and
`Command` records, and the delta-v the thrusters report.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from proxops import profiles
from proxops._rows import l1, l2
from proxops.gnc import controllers
from proxops.gnc.estimators import ESTIMATORS, PassThrough
from proxops.gnc.navigation import Navigator
from proxops.rng import Stream, trial_keys
from proxops.truth.dynamics import CWPropagator
from proxops.truth.thrusters import PaperThruster


class Outcome(IntEnum):
    """How a trial ended."""

    RUNNING = 0
    DOCKED = 1
    COLLISION = 2
    TIMEOUT = 3
    DIVERGED = 4


OUTCOME_NAMES = {o.value: o.name.lower() for o in Outcome if o is not Outcome.RUNNING}

METRICS = (
    "time_s",
    "fuel_l1_mps",
    "fuel_l2_mps",
    "miss_l2_m",
    "miss_yz_l1_m",
    "contact_speed_l2_mps",
    "contact_speed_l1_mps",
    "n_burns",
    "n_dropouts",
    "n_steps",
)
"""Per-trial metrics, all evaluated at the end of the trial (capture for docked trials).
``miss_yz_l1_m`` is the paper's "distance": the L1 miss across the approach axis
(|y|+|z| for the R-bar approach, |x|+|z| for V-bar)."""

COUNT_METRICS = ("n_burns", "n_dropouts", "n_steps")
"""The integer-valued metrics."""


@dataclass(frozen=True)
class RunConfig:
    """One cell of a study: which models run, and for how long."""

    profile: str = "physical"
    arch: str = "deliberative"
    sensor: str = "exact"
    filter: str = "none"
    dt_s: float | None = None
    max_time_s: float | None = None
    approach: str = "rbar"
    """"rbar": the port faces +x (radial), as the authors' code ran the grid; "vbar": +y (along-track)."""
    camera_target: str | None = None
    """Camera sensors: the target model file (JSON, `proxops.scene.target`); None for the shipped one."""

    def resolved_profile(self) -> profiles.Profile:
        return profiles.get(self.profile).with_dt(self.dt_s).with_approach(self.approach)


@dataclass
class TrialResults:
    """Outcome, metrics and final truth state per trial (arrays of length n_trials)."""

    trial_id: np.ndarray
    outcome: np.ndarray
    metrics: dict[str, np.ndarray]
    r_final_lvlh_m: np.ndarray
    v_final_lvlh_mps: np.ndarray
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return self.trial_id.size


def _check_shape(name, a, n):
    a = np.asarray(a, dtype=np.float64)
    if a.shape != (n, 3):
        raise ValueError(f"{name} must have shape (n_trials, 3) = ({n}, 3), got {a.shape}")
    return a


def simulate(
    cfg: RunConfig,
    r0_lvlh_m: np.ndarray,
    v0_lvlh_mps: np.ndarray | None = None,
    *,
    seed: int = 0,
    trial_ids: np.ndarray | None = None,
    record: bool | np.ndarray = False,
    progress=None,
    sensor=None,
) -> TrialResults:
    """Run a batch of trials to their outcomes.

    Parameters
    ----------
    cfg : RunConfig
    r0_lvlh_m, v0_lvlh_mps : (n_trials, 3)
        Initial truth state (velocity zero if omitted).
    seed : int
        Study seed; with `trial_ids` it fixes every random draw of every trial.
    trial_ids : (n_trials,) int, default 0..n-1
    record : bool or (n_trials,) bool mask
        Keep the truth and estimated state at every step of every trial (True) or
        of the trials the mask selects.
    progress : callable(steps_done, max_steps, n_active) or None
    sensor : Sensor or None
        A sensor object to use instead of the one `cfg.sensor` names (your own model).

    Returns
    -------
    TrialResults
    """
    prof = cfg.resolved_profile()
    n_total = np.asarray(r0_lvlh_m).shape[0]
    r = _check_shape("r0_lvlh_m", r0_lvlh_m, n_total).copy()
    v = np.zeros((n_total, 3)) if v0_lvlh_mps is None else _check_shape("v0_lvlh_mps", v0_lvlh_mps, n_total).copy()
    ids = np.arange(n_total) if trial_ids is None else np.asarray(trial_ids, dtype=np.int64)
    if ids.shape != (n_total,):
        raise ValueError(f"trial_ids must have shape ({n_total},), got {ids.shape}")
    if cfg.filter not in ESTIMATORS:
        raise KeyError(f"unknown filter {cfg.filter!r}; available: {', '.join(ESTIMATORS)}")

    dt = prof.dt_s
    max_time = prof.max_time_s if cfg.max_time_s is None else cfg.max_time_s
    max_steps = int(round(max_time / dt))
    port = np.asarray(prof.port_lvlh_m)
    approach_axis = int(np.argmax(np.abs(port)))
    lateral = [i for i in range(3) if i != approach_axis]  # the paper's "distance" is the lateral miss: |y|+|z| on R-bar
    sensor = prof.sensor(cfg.sensor, cfg.camera_target) if sensor is None else sensor
    estimator = prof.kalman if cfg.filter == "kalman" else PassThrough()
    ctx = controllers.ControllerContext(prof.name, prof.n_radps, dt, prof.port_lvlh_m)
    ctrl = controllers.make(cfg.arch, ctx)
    nav = Navigator(estimator, prof.n_radps, dt)
    prop = CWPropagator(prof.n_radps, dt, prof.frozen_velocity)
    paper_thruster = isinstance(prof.thruster, PaperThruster)
    keys = trial_keys(seed, ids)

    # ---- final results, indexed by position in the input batch
    outcome = np.zeros(n_total, np.int8)
    res = {m: np.zeros(n_total, np.int64 if m in COUNT_METRICS else np.float64) for m in METRICS}
    r_final = np.zeros((n_total, 3))
    v_final = np.zeros((n_total, 3))

    # ---- working set (active trials only); every per-trial array lives in `work`
    work = {
        "pos": np.arange(n_total),
        "r": r,
        "v": v,
        "next_due": np.zeros(n_total, np.int64),
        "fuel_l1": np.zeros(n_total),
        "fuel_l2": np.zeros(n_total),
        "n_burns": np.zeros(n_total, np.int64),
        "n_dropouts": np.zeros(n_total, np.int64),
        "key_sensor": keys["sensor"],
        "key_thruster": keys["thruster"],
    }
    gnc_mem = nav.init_memory(r, v)  # GNC side: navigation ...
    gnc_mem.update({"ctrl_" + k: a for k, a in ctrl.init_memory(n_total).items()})  # ... and controller memory
    record_mask = np.broadcast_to(np.asarray(record, bool), (n_total,))
    rec = [] if record_mask.any() else None

    def finish(mask, code, step):
        nonlocal work, gnc_mem
        idx = work["pos"][mask]
        outcome[idx] = code
        rr, vv = work["r"][mask], work["v"][mask]
        d = rr - port
        res["time_s"][idx] = step * dt
        res["n_steps"][idx] = step
        res["fuel_l1_mps"][idx] = work["fuel_l1"][mask]
        res["fuel_l2_mps"][idx] = work["fuel_l2"][mask]
        res["miss_l2_m"][idx] = l2(d)
        res["miss_yz_l1_m"][idx] = np.abs(d[:, lateral[0]]) + np.abs(d[:, lateral[1]])
        res["contact_speed_l2_mps"][idx] = l2(vv)
        res["contact_speed_l1_mps"][idx] = l1(vv)
        res["n_burns"][idx] = work["n_burns"][mask]
        res["n_dropouts"][idx] = work["n_dropouts"][mask]
        r_final[idx], v_final[idx] = rr, vv
        if rec is not None:  # the recorded trajectory ends on the state the outcome was decided on
            kept = record_mask[idx]
            if kept.any():
                rec.append((step, idx[kept], rr[kept], vv[kept], gnc_mem["x_m"][mask][kept], gnc_mem["v_mps"][mask][kept]))
        keep = ~mask
        work = {k: a[keep] for k, a in work.items()}
        gnc_mem = {k: a[keep] for k, a in gnc_mem.items()}

    for k in range(max_steps + 1):
        n = work["pos"].size
        if n == 0:
            break
        if progress is not None and k % 100 == 0:
            progress(k, max_steps, n)
        due = work["next_due"] == k
        # ---- capture and collision, on the truth (paper: only when the controller is due)
        if prof.capture_every_step or due.all():
            docked, hit = _contact(prof, work["r"], work["v"], port)
        else:
            docked, hit = np.zeros(n, bool), np.zeros(n, bool)
            if due.any():
                idx = np.flatnonzero(due)
                docked[idx], hit[idx] = _contact(prof, work["r"][idx], work["v"][idx], port)
        if docked.any() or hit.any():
            if docked.any():
                finish(docked, Outcome.DOCKED, k)
                hit = hit[~docked]
                due = due[~docked]
            if hit.any():
                finish(hit, Outcome.COLLISION, k)
                due = due[~hit]
            n = work["pos"].size
            if n == 0:
                break
        if k == max_steps:
            finish(np.ones(n, bool), Outcome.TIMEOUT, k)
            break

        # ---- GNC: sense, estimate, command (for the trials whose controller is due)
        if due.any():
            all_due = bool(due.all())
            sel = slice(None) if all_due else np.flatnonzero(due)
            r_due, v_due = work["r"][sel], work["v"][sel]
            meas = sensor.measure(r_due, v_due, Stream(work["key_sensor"][sel]), k)
            work["n_dropouts"][sel] += ~meas.valid
            mem = gnc_mem if all_due else {key: a[sel] for key, a in gnc_mem.items()}
            nav.sense(mem, meas)
            r_plan = r_due.copy() if prof.exact_planning_fix else None
            cmd = ctrl.command(nav.state(mem, k * dt, k, r_plan), _ctrl_view(mem))
            # ---- truth: thrusters
            fire = cmd.fire
            t_stream = Stream(work["key_thruster"][sel])
            if paper_thruster:
                v_new = np.where(fire[:, None], prof.thruster.apply(v_due, cmd.v_des_lvlh_mps, t_stream, k), v_due)
                dv = v_new - v_due
            else:
                dv_cmd = np.where(fire[:, None], cmd.v_des_lvlh_mps - mem["v_mps"], 0.0)
                dv = prof.thruster.apply(dv_cmd, t_stream, k)
                v_new = v_due + dv
                mem["v_mps"] = mem["v_mps"] + dv  # the thrusters' report (IMU) reaches navigation
            work["v"][sel] = v_new
            dv_l1 = l1(dv)
            work["n_burns"][sel] += dv_l1 > 0.0
            work["fuel_l1"][sel] += dv_l1
            work["fuel_l2"][sel] += l2(dv)
            work["next_due"][sel] = k + np.maximum(cmd.hold_steps, 1)
            if not all_due:
                for key, a in mem.items():
                    gnc_mem[key][sel] = a
        if rec is not None:
            sel_rec = record_mask[work["pos"]]
            if sel_rec.any():
                rec.append((k, work["pos"][sel_rec], work["r"][sel_rec], work["v"][sel_rec], gnc_mem["x_m"][sel_rec], gnc_mem["v_mps"][sel_rec]))

        # ---- truth: propagate; GNC: predict the estimate and dead-reckon the velocity (physical)
        work["r"], work["v"] = prop.step(work["r"], work["v"])
        if not prof.frozen_velocity:
            nav.propagate(gnc_mem)
        if not (np.isfinite(work["r"]).all() and np.isfinite(work["v"]).all()):
            finish(~np.isfinite(l1(work["r"]) + l1(work["v"])), Outcome.DIVERGED, k + 1)

    if progress is not None:
        progress(max_steps, max_steps, 0)
    traj = _stack_record(rec, dt, ids) if rec is not None else None
    return TrialResults(ids, outcome, res, r_final, v_final, traj)


def _contact(prof, r, v, port):
    """(docked, collision) masks for truth positions and velocities (n, 3)."""
    d = r - port
    if prof.capture_l1_m is not None:  # paper: L1 distance, no speed condition, no collisions
        return l1(d) < prof.capture_l1_m, np.zeros(r.shape[0], bool)
    near = l2(d) <= prof.capture_radius_m
    fast = l2(v) > prof.contact_speed_max_mps
    return near & ~fast, (near & fast) | (l2(r) < prof.keepout_radius_m)


def _ctrl_view(mem):
    return {k[5:]: a for k, a in mem.items() if k.startswith("ctrl_")}


def _stack_record(rec, dt, ids):
    if not rec:
        return {c: np.zeros(0) for c in ("trial", "t_s")}
    steps = np.concatenate([np.full(p.size, k) for k, p, *_ in rec])
    pos = np.concatenate([p for _, p, *_ in rec])
    r = np.concatenate([x[2] for x in rec])
    v = np.concatenate([x[3] for x in rec])
    re = np.concatenate([x[4] for x in rec])
    ve = np.concatenate([x[5] for x in rec])
    order = np.lexsort((steps, pos))
    out = {"trial": ids[pos][order], "t_s": steps[order] * dt}
    for j, a in enumerate("xyz"):
        out[f"{a}_m"] = r[order, j]
    for j, a in enumerate("xyz"):
        out[f"v{a}_mps"] = v[order, j]
    for j, a in enumerate("xyz"):
        out[f"est_{a}_m"] = re[order, j]
    for j, a in enumerate("xyz"):
        out[f"est_v{a}_mps"] = ve[order, j]
    return out
