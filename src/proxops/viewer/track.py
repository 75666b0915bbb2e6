"""One trial's steps, ready to show: truth and estimate, range, speed, burns, mode, outcome.

Everything shown is what the engine recorded (`proxops.trajectory`): the
delivered burns, the controller's own mode, the measurements and dropouts.
A track comes from a trajectory file (`from_file`), a study folder
(`from_study`), a finished run (`run_trial`) or the engine stepping as the
viewer plays (`LiveTrial`). Pure numpy: no viewer import, so it is tested
without a browser.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops import trajectory
from proxops._rows import l1, l2
from proxops.sim import DROPOUT_NAMES, OUTCOME_NAMES, Model, Outcome, RunConfig, init_state, metrics, simulate, step
from proxops.trajectory import mode_labels


@dataclass(frozen=True)
class TrialTrack:
    """Every recorded step of one trial (n_steps rows), SI units.

    Attributes
    ----------
    t_s : (n,) time of each step, s.
    r_lvlh_m, v_lvlh_mps : (n, 3) truth position and velocity (after that step's burn), target LVLH.
    est_r_lvlh_m : (n, 3) navigation estimate of the position, m.
    dv_mps : (n, 3) velocity change the thrusters delivered at each step, m/s.
    mode : (n,) int index into `mode_names`: the controller's own recorded mode.
    dropout : (n,) str, why a due measurement did not arrive ("" otherwise).
    outcome : outcome name ("docked", "collision", ...), or "running" for a live trial not yet decided.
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
    dropout: np.ndarray
    outcome: str
    end_time_s: float

    def __len__(self) -> int:
        return self.t_s.size

    @property
    def range_m(self) -> np.ndarray:
        """(n,) Euclidean distance of the inspector to the docking port, m."""
        return l2(self.r_lvlh_m - self.port_lvlh_m)

    @property
    def speed_mps(self) -> np.ndarray:
        return l2(self.v_lvlh_mps)

    @property
    def dv_cum_l2_mps(self) -> np.ndarray:
        """(n,) cumulative sum of the burns' Euclidean norms, m/s (the `fuel_l2_mps` metric)."""
        return np.cumsum(l2(self.dv_mps))

    @property
    def dv_cum_l1_mps(self) -> np.ndarray:
        """(n,) cumulative sum of the burns' L1 norms, m/s (the paper's fuel, `fuel_l1_mps`)."""
        return np.cumsum(l1(self.dv_mps))

    @property
    def burns_cum(self) -> np.ndarray:
        """(n,) number of burns so far (the `n_burns` metric)."""
        return np.cumsum(l1(self.dv_mps) > 0.0)

    @property
    def arch_kind(self) -> str:
        return {"deliberative": "mode", "reactive": "dominant behaviour"}.get(self.cfg.arch, "mode")


def from_columns(cols: dict, trial: int, cfg: RunConfig, mode_names, outcome: str, end_time_s: float) -> TrialTrack:
    """The track of `trial` from trajectory columns (`proxops.trajectory.COLUMNS`)."""
    sel = np.flatnonzero(np.asarray(cols["trial_id"]) == trial)
    if sel.size == 0:
        have = np.unique(np.asarray(cols["trial_id"]))
        raise KeyError(f"trial {trial} is not in the trajectory (it has trials {have[:10].tolist()}{'...' if have.size > 10 else ''})")
    sel = sel[np.argsort(np.asarray(cols["t_s"])[sel], kind="stable")]

    def stack(names):
        return np.column_stack([np.asarray(cols[c], dtype=np.float64)[sel] for c in names])

    names = tuple(mode_names)
    index = {name: i for i, name in enumerate(names)}
    recorded = [str(m) for m in np.asarray(cols["mode"], dtype=object)[sel]]
    for m in recorded:
        if m not in index:
            index[m] = len(names)
            names = names + (m,)
    return TrialTrack(
        cfg=cfg, trial=int(trial), port_lvlh_m=np.asarray(cfg.resolved_profile().port_lvlh_m, dtype=np.float64),
        t_s=np.asarray(cols["t_s"], dtype=np.float64)[sel], r_lvlh_m=stack(("x_m", "y_m", "z_m")),
        v_lvlh_mps=stack(("vx_mps", "vy_mps", "vz_mps")), est_r_lvlh_m=stack(("est_x_m", "est_y_m", "est_z_m")),
        dv_mps=stack(("dv_x_mps", "dv_y_mps", "dv_z_mps")), mode=np.array([index[m] for m in recorded], np.int64),
        mode_names=names, dropout=np.asarray(cols["dropout"], dtype=object)[sel], outcome=outcome, end_time_s=float(end_time_s),
    )


def run_trial(cfg: RunConfig, r0_lvlh_m, *, seed: int = 0, trial: int = 0, draw_id: int | None = None) -> TrialTrack:
    """Run one trial to its outcome and keep every step.

    Parameters
    ----------
    r0_lvlh_m : (3,) initial offset from the CW origin, m (zero initial velocity).
    draw_id : the key of its random draws (default: the trial number; a study's rows store theirs).
    """
    r0 = _r0(r0_lvlh_m)
    res = simulate(cfg, r0[None, :], seed=seed, trial_ids=np.array([trial]), draw_ids=None if draw_id is None else [draw_id],
                   record=True)
    outcome = OUTCOME_NAMES.get(int(res.outcome[0]), "running")
    return from_columns(res.trajectory, trial, cfg, res.mode_names, outcome, res.metrics["time_s"][0])


def _r0(r0_lvlh_m) -> np.ndarray:
    r0 = np.asarray(r0_lvlh_m, dtype=np.float64)
    if r0.shape != (3,):
        raise ValueError(f"r0_lvlh_m must have shape (3,), got {r0.shape}")
    return r0


class LiveTrial:
    """One trial that the engine steps on demand: the live viewer plays it as it is computed.

    `advance_to(k)` runs `proxops.sim.step` until step k is recorded or the
    trial has finished; `track` is what has been recorded so far (views into
    buffers that grow with the trial, so each step costs the same).
    """

    def __init__(self, cfg: RunConfig, r0_lvlh_m, *, seed: int = 0, trial: int = 0):
        self.cfg, self.trial = cfg, int(trial)
        self.model = Model.build(cfg)
        self.state = init_state(self.model, _r0(r0_lvlh_m)[None, :], seed=seed, trial_ids=np.array([trial]))
        rows = self.model.max_steps + 2
        self._t = np.zeros(rows)
        self._r, self._v, self._est, self._dv = (np.zeros((rows, 3)) for _ in range(4))
        self._mode = np.zeros(rows, np.int64)
        self._dropout = np.zeros(rows, np.int8)
        self._n = 0
        self.finished = False
        self._settle()  # a trial that starts captured has its one row now
        self.track = self._build() if self.finished else None
        self.advance_to(0)

    @property
    def max_steps(self) -> int:
        return self.model.max_steps

    def _append(self, step_k, r, v, est, dv, mode, dropout) -> None:
        k = self._n
        self._t[k] = step_k * self.model.dt_s
        self._r[k], self._v[k], self._est[k], self._dv[k] = r, v, est, dv
        self._mode[k], self._dropout[k] = mode, dropout
        self._n += 1

    def _settle(self) -> None:
        s = self.state
        if not self.finished and s.outcome[0] != Outcome.RUNNING:
            self._append(s.step[0], s.r_lvlh_m[0], s.v_lvlh_mps[0], s.nav["x_m"][0], 0.0, s.mode[0], 0)
            self.finished = True

    def advance_to(self, k: int) -> TrialTrack:
        """Step until the track holds step `k` (or the trial ended); returns the track."""
        grew = False
        try:
            while self._n <= k and not self.finished:
                self.state = step(self.model, self.state)
                tel = self.state.telemetry
                self._append(tel.step[0], tel.r_lvlh_m[0], tel.v_lvlh_mps[0], tel.est_r_lvlh_m[0], tel.dv_lvlh_mps[0],
                             tel.mode[0], tel.dropout[0])
                self._settle()
                grew = True
        finally:  # a controller that raised: the steps before it stay shown
            if grew:
                self.track = self._build()
        return self.track

    def _build(self) -> TrialTrack:
        s, n = self.state, self._n
        codes = self._mode[:n]
        top = max(len(self.model.mode_names), int(codes.max(initial=-1)) + 1)
        return TrialTrack(
            cfg=self.cfg, trial=self.trial, port_lvlh_m=self.model.port_lvlh_m, t_s=self._t[:n], r_lvlh_m=self._r[:n],
            v_lvlh_mps=self._v[:n], est_r_lvlh_m=self._est[:n], dv_mps=self._dv[:n], mode=codes,
            mode_names=tuple(mode_labels(self.model.mode_names, np.arange(top)).tolist()),
            dropout=np.asarray(DROPOUT_NAMES, dtype=object)[self._dropout[:n]],
            outcome=OUTCOME_NAMES.get(int(s.outcome[0]), "running"), end_time_s=float(metrics(self.model, s)["time_s"][0]),
        )


def from_file(path: str | Path, trial: int) -> TrialTrack:
    """A trial of a trajectory file (from `proxops run --trajectory`), replayed from its own description."""
    cols, meta = trajectory.read(path)
    if meta is None:
        raise ValueError(f"{path}: the file carries no run description (written by an older proxops?); re-record it with `proxops run --trajectory`")
    meta = trajectory.check_metadata(meta, path)
    cfg = RunConfig.from_dict(meta["config"])
    row = meta["trials"].get(str(int(trial)))
    if row is None:
        have = sorted(int(t) for t in meta["trials"])
        raise KeyError(f"trial {trial} is not in the trajectory (it has trials {have[:10]}{'...' if len(have) > 10 else ''})")
    return from_columns(cols, trial, cfg, meta["mode_names"], row["outcome"], row["time_s"])


def from_study(root: str | Path, trial: int) -> TrialTrack:
    """A trial of a study folder: its stored trajectory if the study kept one, else re-run
    alone from its seed (trials are addressable, so the re-run is the stored trial)."""
    from proxops.study import store
    from proxops.study.runner import run_chunk, stored_trial, trial_task

    root = Path(root)
    con = store.connect(root)  # verifies the chunks once for the row and the trajectory
    row, group = stored_trial(root, trial, con)
    cfg = group.cfg
    stored = None
    if store.has_view(con, "trajectories"):
        stored = con.execute("SELECT * FROM trajectories WHERE trial_id = ? ORDER BY t_s", [int(trial)]).fetchnumpy()
    if stored is not None and len(stored["t_s"]):
        names = Model.build(cfg).mode_names
        return from_columns(stored, trial, cfg, names, row["outcome_name"], row["time_s"])
    _, rows, traj = run_chunk(trial_task(row, group, record=True))  # re-run alone, exactly as stored
    return from_columns(traj, trial, cfg, Model.build(cfg).mode_names, str(rows["outcome_name"][0]), float(rows["time_s"][0]))


def hold_points(root: str | Path) -> list[tuple[str, np.ndarray]]:
    """The hold points of a study folder's start groups: (name, (3,) LVLH m) each, from its manifest ([] for a study
    without `[[starts]]`)."""
    from proxops.study import store

    manifest = store.read_manifest(Path(root)) or {}
    return [(g["name"], np.asarray(g["center_cm"], dtype=np.float64) / 100.0)
            for g in (manifest.get("study") or {}).get("starts") or []]
