"""One trial's steps, ready to show: truth and estimate, range, speed, delta-v, mode, outcome.

Built either by running the trial (`run_trial`, live mode) or from a stored
trajectory table (`load_trajectory` + `from_table`, replay mode). Pure numpy:
no viewer import, so the derived series are tested without a browser.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops.gnc.controllers.deliberative import CLOSING, FINAL_APPROACH, HOMING, MODE_NAMES, DeliberativeParams
from proxops.gnc.controllers.reactive import BEHAVIOURS, Reactive, ReactiveParams
from proxops.gnc import controllers
from proxops.sim import OUTCOME_NAMES, RunConfig, simulate
from proxops.truth.dynamics import CWPropagator

TRAJECTORY_COLUMNS = ("trial", "t_s", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "est_x_m", "est_y_m", "est_z_m")


@dataclass(frozen=True)
class TrialTrack:
    """Every recorded step of one trial (n_steps rows), SI units.

    Attributes
    ----------
    t_s : (n,) time of each step, s.
    r_lvlh_m, v_lvlh_mps : (n, 3) truth position and velocity (after that step's burn), target LVLH.
    est_r_lvlh_m : (n, 3) navigation estimate of the position, m.
    dv_mps : (n, 3) velocity change applied at each step (the burn), m/s.
    mode : (n,) int index into `mode_names`: the deliberative mode or the dominant
        reactive behaviour, evaluated from the estimate as the controller sees it.
    outcome : outcome name ("docked", "collision", ...) or "unknown".
    """

    cfg: RunConfig
    trial: int
    port_lvlh_m: np.ndarray
    t_s: np.ndarray
    r_lvlh_m: np.ndarray
    v_lvlh_mps: np.ndarray
    est_r_lvlh_m: np.ndarray
    dv_mps: np.ndarray
    mode: np.ndarray
    mode_names: tuple[str, ...]
    outcome: str
    end_time_s: float

    def __len__(self) -> int:
        return self.t_s.size

    @property
    def range_m(self) -> np.ndarray:
        """(n,) Euclidean distance of the inspector to the docking port, m."""
        return np.linalg.norm(self.r_lvlh_m - self.port_lvlh_m, axis=1)

    @property
    def speed_mps(self) -> np.ndarray:
        return np.linalg.norm(self.v_lvlh_mps, axis=1)

    @property
    def dv_cum_l2_mps(self) -> np.ndarray:
        """(n,) cumulative sum of the burns' Euclidean norms, m/s (the `fuel_l2_mps` metric)."""
        return np.cumsum(np.linalg.norm(self.dv_mps, axis=1))

    @property
    def dv_cum_l1_mps(self) -> np.ndarray:
        """(n,) cumulative sum of the burns' L1 norms, m/s (the paper's fuel, `fuel_l1_mps`)."""
        return np.cumsum(np.abs(self.dv_mps).sum(axis=1))

    @property
    def arch_kind(self) -> str:
        return {"deliberative": "mode", "reactive": "dominant behaviour"}.get(self.cfg.arch, "mode")


def burns(cfg: RunConfig, r_lvlh_m: np.ndarray, v_lvlh_mps: np.ndarray, v0_lvlh_mps=None) -> np.ndarray:
    """The velocity change at each recorded step: recorded velocity minus the coasted one.

    The loop records each step after its burn and before propagation, so
    ``dv[k] = v[k] - coast(r[k-1], v[k-1])``; ``dv[0] = v[0] - v0`` (v0 = 0 when not given).
    Steps are treated as a batch along the first axis.

    Returns
    -------
    (n, 3) m/s.
    """
    prof = cfg.resolved_profile()
    prop = CWPropagator(prof.n_radps, prof.dt_s, prof.frozen_velocity)
    dv = np.empty_like(v_lvlh_mps)
    dv[0] = v_lvlh_mps[0] - (np.zeros(3) if v0_lvlh_mps is None else np.asarray(v0_lvlh_mps))
    if len(v_lvlh_mps) > 1:
        _, v_coast = prop.step(r_lvlh_m[:-1], v_lvlh_mps[:-1])
        dv[1:] = v_lvlh_mps[1:] - v_coast
    # Coasting in floating point leaves ~1e-19 m/s residues; a thruster pulse is never that small.
    dv[np.abs(dv) < 1e-12] = 0.0
    return dv


def modes(cfg: RunConfig, est_r_lvlh_m: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Mode index per step and the mode names, from the controller's own rules applied to the estimate."""
    prof = cfg.resolved_profile()
    n = est_r_lvlh_m.shape[0]
    if cfg.arch == "deliberative":
        p = DeliberativeParams.for_profile(prof.name)
        d = np.linalg.norm(est_r_lvlh_m, axis=1)
        tol = 1.0 + 1e-9  # as the controller: inclusive thresholds
        m = np.where(d <= p.final_approach_m * tol, FINAL_APPROACH, np.where(d <= p.closing_m * tol, CLOSING, HOMING))
        return m.astype(np.int64), tuple(MODE_NAMES[i] for i in sorted(MODE_NAMES))
    if cfg.arch == "reactive":
        ctx = controllers.ControllerContext(prof.name, prof.n_radps, prof.dt_s, prof.port_lvlh_m)
        w, _ = Reactive(ctx, ReactiveParams.for_profile(prof.name)).weights(est_r_lvlh_m)
        return np.argmax(w, axis=1).astype(np.int64), BEHAVIOURS
    return np.zeros(n, np.int64), (cfg.arch,)


def _track(cfg, trial, t_s, r, v, est, outcome, end_time_s, v0=None) -> TrialTrack:
    prof = cfg.resolved_profile()
    m, names = modes(cfg, est)
    return TrialTrack(
        cfg=cfg, trial=int(trial), port_lvlh_m=np.asarray(prof.port_lvlh_m, dtype=np.float64),
        t_s=t_s, r_lvlh_m=r, v_lvlh_mps=v, est_r_lvlh_m=est, dv_mps=burns(cfg, r, v, v0),
        mode=m, mode_names=names, outcome=outcome, end_time_s=float(end_time_s),
    )


def run_trial(cfg: RunConfig, r0_lvlh_m, *, seed: int = 0, trial: int = 0) -> TrialTrack:
    """Run one trial (the live mode's simulation) and keep every step.

    Parameters
    ----------
    r0_lvlh_m : (3,) initial offset from the CW origin, m (zero initial velocity).
    """
    r0 = np.asarray(r0_lvlh_m, dtype=np.float64)
    if r0.shape != (3,):
        raise ValueError(f"r0_lvlh_m must have shape (3,), got {r0.shape}")
    res = simulate(cfg, r0[None, :], seed=seed, trial_ids=np.array([trial]), record=True)
    cols = res.trajectory
    outcome = OUTCOME_NAMES.get(int(res.outcome[0]), "running")
    t, r, v, est = _columns(cols, trial)
    return _track(cfg, trial, t, r, v, est, outcome, res.metrics["time_s"][0])


def load_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """Read a trajectory table (Parquet, or CSV if the name ends in .csv) as columns."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path)
    table = pacsv.read_csv(path) if path.suffix.lower() == ".csv" else pq.read_table(path)
    cols = {name: table.column(name).to_numpy() for name in table.column_names}
    missing = [c for c in TRAJECTORY_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{path}: not a proxops trajectory, missing columns {', '.join(missing)}")
    return cols


def _columns(cols, trial):
    sel = np.flatnonzero(np.asarray(cols["trial"]) == trial)
    if sel.size == 0:
        have = np.unique(np.asarray(cols["trial"]))
        raise KeyError(f"trial {trial} is not in the trajectory (it has trials {have[:10].tolist()}{'...' if have.size > 10 else ''})")
    sel = sel[np.argsort(np.asarray(cols["t_s"])[sel], kind="stable")]
    stack = lambda names: np.column_stack([np.asarray(cols[c], dtype=np.float64)[sel] for c in names])  # noqa: E731
    return (
        np.asarray(cols["t_s"], dtype=np.float64)[sel],
        stack(("x_m", "y_m", "z_m")),
        stack(("vx_mps", "vy_mps", "vz_mps")),
        stack(("est_x_m", "est_y_m", "est_z_m")),
    )


def from_table(cols: dict[str, np.ndarray], trial: int, cfg: RunConfig, *, seed: int | None = None) -> TrialTrack:
    """A stored trial for replay.

    The table holds the states but not the outcome; with `seed` the trial is
    re-run from its first recorded state and the outcome kept if the re-run
    reproduces the stored truth (else the outcome is "unknown").
    """
    t, r, v, est = _columns(cols, trial)
    outcome, end = "unknown", t[-1]
    if seed is not None:
        again = run_trial(cfg, r[0], seed=seed, trial=trial)
        if len(again) == len(t) and np.allclose(again.r_lvlh_m, r, rtol=0, atol=1e-9):
            outcome, end = again.outcome, again.end_time_s
    return _track(cfg, trial, t, r, v, est, outcome, end)


def from_study(root: str | Path, trial: int) -> TrialTrack:
    """A trial of a study folder: its stored trajectory if the study kept one, else re-run
    alone from its seed (trials are addressable, so the re-run is the stored trial)."""
    from proxops.study import store
    from proxops.study.runner import stored_trial

    root = Path(root)
    row, cfg = stored_trial(root, trial)
    stored = None
    if (root / store.TRAJECTORIES).is_dir() and any((root / store.TRAJECTORIES).glob("*.parquet")):
        stored = store.connect(root).execute("SELECT * FROM trajectories WHERE trial = ? ORDER BY t_s", [int(trial)]).fetchnumpy()
    if stored is not None and len(stored["t_s"]):
        t, r, v, est = _columns(stored, trial)
        return _track(cfg, trial, t, r, v, est, row["outcome_name"], row["time_s"])
    r0 = np.array([row["x0_cm"], row["y0_cm"], row["z0_cm"]]) / 100.0
    return run_trial(cfg, r0, seed=int(row["seed"]), trial=int(trial))
