"""Report figures as PNG bytes (matplotlib, Agg): the comparison figures of any study, and the
paper's Figs. 8-12 from a study's stored trajectories. Inside a `rendering_pool` each figure function
returns a `Rendering` of its PNG instead (``bytes(r)`` gives the bytes)."""

from __future__ import annotations

import contextlib
import io
import math
import os
import pickle
import zlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from proxops.profiles import APPROACH_PORTS_M, PORT_RBAR_M  # noqa: E402  (the paper's figures show R-bar trials)
from proxops.report.stats import bootstrap_mean_interval, min_span_limits  # noqa: E402

COLOURS = {"deliberative": "#1f5fa8", "reactive": "#d0621b"}
STYLES = {("exact", "none"): "-", ("laser", "none"): ":", ("laser", "kalman"): "--", ("camera", "none"): "-.", ("camera", "kalman"): (0, (5, 1))}
PALETTE = ("#1f5fa8", "#d0621b", "#2a9d4b", "#8e44ad", "#c0392b", "#7f8c8d", "#b7950b", "#16a085")

SPEED_FLOOR_CM_S = 0.5
"""The least span of a velocity axis, cm/s: a ripple smaller than this is drawn flat."""
SPEED_SPAN_FRACTION = 0.25
"""... or this fraction of the largest speed drawn, whichever is larger."""
ECDF_SPAN_FRACTION = 0.02
"""The least span of a distribution's value axis, as a fraction of its largest |value|."""
SCATTER_MAX_POINTS = 20_000
"""Scatter plots draw at most this many points per label (a fixed-seed sample; fronts use every point)."""


RENDER_WORKERS_MAX = 4
"""`rendering_pool` uses at most this many worker processes (and no more than the machine's cores)."""

_pool = None
"""The worker pool while a `rendering_pool` is open, else None (figures render where they are made)."""


def _png(fig) -> PNG:
    """The figure as PNG bytes; inside a `rendering_pool`, a `Rendering` a worker fills in (the figure is closed either way)."""
    if _pool is not None:
        data = pickle.dumps(fig)
        plt.close(fig)
        return Rendering(_pool.submit(_render_pickled, data), data)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _render_pickled(data: bytes) -> bytes:
    """A pickled figure's PNG (run by the pool's workers; the same bytes as rendering the figure itself)."""
    return _png(pickle.loads(data))


def _ready() -> None:
    """Nothing: sent to each worker as it starts, so that it imports matplotlib while the report is computed."""


class Rendering:
    """A figure's PNG that a `rendering_pool` worker is drawing; ``bytes(r)`` waits for it.

    Where the worker failed (it was killed, say), the figure renders here instead, so a report
    never goes without a figure it would have had."""

    __slots__ = ("_future", "_data")

    def __init__(self, future, data: bytes):
        self._future, self._data = future, data

    def __bytes__(self) -> bytes:
        try:
            return self._future.result()
        except Exception:  # noqa: BLE001 - the pool broke: draw it in this process
            return _png(pickle.loads(self._data))


@contextlib.contextmanager
def rendering_pool(workers: int | None = None):
    """Render the figures made inside this block in worker processes, while this one goes on (and compute
    what the report hands them as a `Deferred`).

    Drawing (matplotlib's Agg, twice per figure for the tight bounding box) is most of a
    report's time, and one figure does not depend on another: each is pickled as it is made
    and drawn by a worker (the same PNG bytes as drawn here; `tests/test_report.py`). The
    workers start on entry, importing matplotlib while the report's tables are computed.
    `workers` defaults to the machine's cores, at most `RENDER_WORKERS_MAX`; with one, figures
    render where they are made. Every `Rendering` made inside must be read before the block ends.
    """
    global _pool
    n = min(RENDER_WORKERS_MAX, os.cpu_count() or 1) if workers is None else workers
    if n < 2 or _pool is not None:
        yield
        return
    from proxops.study.executors import watched_pool

    pool = watched_pool(n)  # a killed report leaves no worker behind
    for _ in range(n):
        pool.submit(_ready)
    _pool = pool
    try:
        yield
    finally:
        _pool = None
        pool.shutdown(wait=True, cancel_futures=True)


class Deferred:
    """The value of ``fn(*args)``, computed by a `rendering_pool` worker (or here, at once, outside one); ``result()``
    waits for it, and computes it here where the worker failed."""

    __slots__ = ("_future", "_fn", "_args", "_value")

    def __init__(self, fn, *args):
        self._fn, self._args, self._future, self._value = fn, args, None, None
        if _pool is None:
            self._value = fn(*args)
        else:
            self._future = _pool.submit(fn, *args)

    def result(self):
        if self._future is None:
            return self._value
        try:
            return self._future.result()
        except Exception:  # noqa: BLE001 - the pool broke: compute it in this process
            return self._fn(*self._args)


PNG = bytes | Rendering
"""A figure's PNG: its bytes, or inside a `rendering_pool` the `Rendering` that holds them."""


def load_sample_trajectories(con, profile: str, ic_cm) -> dict:
    """The first stored trajectory of each (arch, sensor, filter) cell at one initial condition.

    Returns {(arch, sensor, filter): dict of column arrays}.
    """
    try:
        con.execute("SELECT 1 FROM trajectories LIMIT 1")
    except Exception:  # no trajectories view: the study stored none
        return {}
    x, y, z = ic_cm
    cols = {r[0] for r in con.execute("DESCRIBE trials").fetchall()}
    # the built-in controllers without a study label; initial states compared in cm rounded to 1e-6
    if "x0_m" in cols:
        where_ic = "round(x0_m * 100, 6) = ? AND round(y0_m * 100, 6) = ? AND round(z0_m * 100, 6) = ?"
    else:  # a study folder written before the initial state was stored in metres
        where_ic = "x0_cm = ? AND y0_cm = ? AND z0_cm = ?"
    where_label = "AND label = arch" if "label" in cols else ""
    q = f"""
        WITH firsts AS (
            SELECT arch, sensor, filter, min(trial_id) AS trial_id FROM trials
            WHERE profile = ? AND approach = 'rbar' AND {where_ic} {where_label}
              AND trial_id IN (SELECT DISTINCT trial_id FROM trajectories)
            GROUP BY ALL)
        SELECT f.arch, f.sensor, f.filter, j.* FROM trajectories j JOIN firsts f ON j.trial_id = f.trial_id
        ORDER BY j.trial_id, j.t_s
    """
    res = con.execute(q, [profile, x, y, z]).fetchnumpy()
    out = {}
    if len(res["trial_id"]) == 0:
        return out
    keys = list(zip(res["arch"], res["sensor"], res["filter"]))
    for key in dict.fromkeys(keys):
        m = np.array([k == key for k in keys])
        out[tuple(str(s) for s in key)] = {c: np.asarray(v)[m] for c, v in res.items() if c not in ("arch", "sensor", "filter")}
    return out


def _dist_to_port_cm(tr, port_m=PORT_RBAR_M):
    return np.sqrt((tr["x_m"] - port_m[0]) ** 2 + (tr["y_m"] - port_m[1]) ** 2 + (tr["z_m"] - port_m[2]) ** 2) * 100


def velocity_axis_limits(values_cm_s: np.ndarray, nonnegative: bool = False) -> tuple[float, float] | None:
    """y-limits of a velocity figure (cm/s): at least `SPEED_FLOOR_CM_S` or `SPEED_SPAN_FRACTION` of
    the largest speed, so sub-mm/s ripple on a steady approach is not magnified to fill the axis."""
    return min_span_limits(values_cm_s, floor=SPEED_FLOOR_CM_S, fraction=SPEED_SPAN_FRACTION, nonnegative=nonnegative)


def velocity_profiles(trajs: dict, which: list[tuple], quantity: str, title: str) -> PNG | None:
    """x-velocity (`quantity`="vx") or total speed ("speed") against distance to the port (Figs. 9-12), as PNG."""
    fig = velocity_profile_figure(trajs, which, quantity, title)
    return None if fig is None else _png(fig)


def velocity_profile_figure(trajs: dict, which: list[tuple], quantity: str, title: str):
    """The matplotlib figure of `velocity_profiles` (None when no listed cell has a trajectory)."""
    present = [k for k in which if k in trajs]
    if not present:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    drawn = []
    for key in present:
        tr = trajs[key]
        d = _dist_to_port_cm(tr)
        if quantity == "vx":
            val = tr["vx_mps"] * 100
        else:
            val = np.sqrt(tr["vx_mps"] ** 2 + tr["vy_mps"] ** 2 + tr["vz_mps"] ** 2) * 100
        arch, sensor, filt = key
        label = f"{arch}, {sensor}" + ("" if filt == "none" else f"+{filt}")
        ax.plot(d, val, STYLES.get((sensor, filt), "-"), color=COLOURS.get(arch, "k"), lw=1.2, label=label)
        drawn.append(val)
    lim = velocity_axis_limits(np.concatenate(drawn), nonnegative=quantity == "speed")
    if lim is not None:
        ax.set_ylim(*lim)
    ax.set_xlabel("distance to docking port (cm)")
    ax.set_ylabel("x-velocity (cm/s)" if quantity == "vx" else "total velocity (cm/s)")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig


def sensor_error(trajs: dict, arch: str, sensor: str, title: str) -> PNG | None:
    """Estimate error against distance, filtered and unfiltered (Fig. 8; Fig. 7 for the sensor alone)."""
    cells = [(arch, sensor, "none"), (arch, sensor, "kalman")]
    present = [k for k in cells if k in trajs]
    if not present:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    for key, colour in zip(cells, ("#999999", "#1f5fa8")):
        if key not in trajs:
            continue
        tr = trajs[key]
        d = np.sqrt(tr["x_m"] ** 2 + tr["y_m"] ** 2 + tr["z_m"] ** 2) * 100
        e = np.sqrt((tr["est_x_m"] - tr["x_m"]) ** 2 + (tr["est_y_m"] - tr["y_m"]) ** 2 + (tr["est_z_m"] - tr["z_m"]) ** 2) * 100
        ok = np.isfinite(e)
        ax.plot(d[ok], e[ok], ".", ms=1.5, color=colour, label="filtered (Kalman)" if key[2] == "kalman" else "unfiltered")
    ax.set_xlabel("distance to CW origin (cm)")
    ax.set_ylabel("position estimate error (cm)")
    ax.set_ylim(bottom=0)
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, markerscale=6)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def paper_figures(trajs: dict, ic_label: str) -> list[tuple[str, PNG]]:
    """The paper's Figs. 8-12 for one profile, those the stored trajectories allow."""
    ex = ("exact", "none")
    la = ("laser", "none")
    lk = ("laser", "kalman")
    specs = [
        ("Fig. 9: x-velocity, deliberative and reactive, exact sensor",
         lambda: velocity_profiles(trajs, [("deliberative",) + ex, ("reactive",) + ex], "vx", f"x-velocity, exact sensor, IC {ic_label} cm")),
        ("Fig. 10: x-velocity, reactive, filtered and unfiltered laser",
         lambda: velocity_profiles(trajs, [("reactive",) + la, ("reactive",) + lk, ("reactive",) + ex], "vx", f"reactive x-velocity, laser, IC {ic_label} cm")),
        ("Fig. 11: total velocity, exact sensor",
         lambda: velocity_profiles(trajs, [("deliberative",) + ex, ("reactive",) + ex], "speed", f"total velocity, exact sensor, IC {ic_label} cm")),
        ("Fig. 12: total velocity, unfiltered laser",
         lambda: velocity_profiles(trajs, [("deliberative",) + la, ("reactive",) + la], "speed", f"total velocity, unfiltered laser, IC {ic_label} cm")),
        ("Fig. 8: laser error against distance, filtered and unfiltered (reactive trial)",
         lambda: sensor_error(trajs, "reactive", "laser", f"laser estimate error, IC {ic_label} cm")),
        ("Fig. 8 (camera): camera error against distance, filtered and unfiltered (reactive trial)",
         lambda: sensor_error(trajs, "reactive", "camera", f"camera estimate error, IC {ic_label} cm")),
    ]
    out = []
    for title, make in specs:
        png = make()
        if png is not None:
            out.append((title, png))
    return out


# ---- comparison figures: any study, one line or colour per architecture label


def label_colours(labels: list[str]) -> dict[str, str]:
    """A colour per label: the paper's two colours for the unlabelled built-ins, then a palette."""
    free = [c for c in PALETTE if c not in COLOURS.values()]
    others = [lab for lab in labels if lab not in COLOURS]
    return {lab: COLOURS[lab] if lab in COLOURS else free[others.index(lab) % len(free)] for lab in labels}


def distributions(samples: dict[str, dict[str, np.ndarray]], metrics: list[tuple[str, str]], title: str) -> PNG | None:
    """Empirical CDFs, one panel per metric and one line per label.

    `samples` is {label: {metric key: values (n,)}} over the trials to draw (docked);
    `metrics` is [(metric key, axis title)]. None when no label has a value.
    """
    if not any(np.isfinite(v).any() for s in samples.values() for v in s.values()):
        return None
    colours = label_colours(list(samples))
    # the tight layout as an engine: computed when the figure is drawn (by a `rendering_pool` worker)
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.3 * len(metrics), 3.0), squeeze=False, layout="tight")
    for ax, (key, axis_title) in zip(axes[0], metrics):
        drawn = []
        for lab, s in samples.items():
            v = np.sort(s[key][np.isfinite(s[key])])
            if v.size == 0:
                continue
            ax.step(v, np.arange(1, v.size + 1) / v.size, where="post", color=colours[lab], lw=1.3, label=f"{lab} (n={v.size})")
            drawn.append(v)
        if drawn:
            lim = min_span_limits(np.concatenate(drawn), floor=0.0, fraction=ECDF_SPAN_FRACTION)
            if lim is not None and lim[1] > lim[0]:
                ax.set_xlim(*lim)
        ax.set_xlabel(axis_title, fontsize=9)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("fraction of docked trials")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def _sample(n: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= SCATTER_MAX_POINTS else np.sort(rng.choice(n, SCATTER_MAX_POINTS, replace=False))


def capture_rates(rows: list[tuple[str, str, float, tuple[float, float]]], title: str) -> PNG | None:
    """Capture rate with its 95 % interval: rows of (name, label, rate, (lo, hi)), one bar each."""
    if not rows:
        return None
    labels = list(dict.fromkeys(r[1] for r in rows))
    colours = label_colours(labels)
    fig, ax = plt.subplots(figsize=(7.0, 0.8 + 0.28 * len(rows)))
    ypos = np.arange(len(rows))[::-1]
    for y, (_, lab, rate, (lo, hi)) in zip(ypos, rows):
        ax.errorbar(rate, y, xerr=[[max(0.0, rate - lo)], [max(0.0, hi - rate)]], fmt="o", ms=4, capsize=3, color=colours[lab])
    ax.set_yticks(ypos, [r[0] for r in rows], fontsize=8)
    ax.set_ylim(-0.6, len(rows) - 0.4)
    ax.set_xlim(-0.02, 1.02)
    ax.set_xlabel("capture rate (Wilson 95 % interval)")
    ax.grid(alpha=0.3, axis="x")
    ax.set_title(title, fontsize=10)
    return _png(fig)


OUTCOME_MARKERS = {"docked": "o", "keepout": "x", "hard_contact": "^", "collision": "x", "timeout": "s", "diverged": "D"}


def dispersion_map(points: dict[str, dict[str, np.ndarray]], axes_titles: tuple[str, str], title: str) -> PNG | None:
    """Initial positions of a dispersed study, one panel per label: docked trials coloured by fuel
    (L1, cm/s), the others drawn in grey with a marker per outcome.

    `points` is {label: {"a_cm": (n,), "b_cm": (n,), "fuel_l1_cm_s": (n,), "outcome": (n,) str}}, with
    ``outcome`` the outcome name or, for collisions, the collision reason.
    """
    if not points:
        return None
    rng = np.random.default_rng(0)
    docked_fuel = np.concatenate([p["fuel_l1_cm_s"][p["outcome"] == "docked"] for p in points.values()])
    finite = docked_fuel[np.isfinite(docked_fuel)]
    # colour range from the 2nd to the 98th percentile: one costly outlier must not flatten the rest
    vmin, vmax = (float(v) for v in np.percentile(finite, [2, 98])) if finite.size else (0.0, 1.0)
    if vmax - vmin < 1e-9:
        vmax = vmin + 1e-9
    n = len(points)
    fig, axes = plt.subplots(1, n, figsize=(min(4.0 * n, 14.0), 3.8), squeeze=False, sharex=True, sharey=True)
    sc = None
    for ax, (lab, p) in zip(axes[0], points.items()):
        keep = _sample(p["a_cm"].size, rng)
        a, b, f, o = p["a_cm"][keep], p["b_cm"][keep], p["fuel_l1_cm_s"][keep], p["outcome"][keep]
        for name, marker in OUTCOME_MARKERS.items():
            m = o == name
            if not m.any():
                continue
            if name == "docked":
                sc = ax.scatter(a[m], b[m], c=f[m], s=9, marker=marker, cmap="viridis", vmin=vmin, vmax=vmax, lw=0, rasterized=True)
            else:
                ax.scatter(a[m], b[m], s=16, marker=marker, color="#555555", lw=0.9, label=f"{name} ({int(m.sum())})", rasterized=True)
        ax.set_title(lab, fontsize=9)
        ax.set_xlabel(axes_titles[0], fontsize=9)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    axes[0][0].set_ylabel(axes_titles[1], fontsize=9)
    if sc is not None:
        fig.colorbar(sc, ax=axes[0].tolist(), label="fuel, L1 (cm/s), docked", extend="both")
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def load_label_trajectories(con, view: str, profile: str, approach: str, sensor: str, filt: str) -> dict[str, dict]:
    """The first stored trajectory of each label of one (profile, approach, sensor, filter).

    Every label records the same initial states, so the first stored trials share theirs.
    Returns {label: dict of column arrays, with ``r0_m`` (3,) of the trial}; {} without trajectories.
    """
    try:
        con.execute("SELECT 1 FROM trajectories LIMIT 1")
    except Exception:  # no trajectories view: the study stored none
        return {}
    q = f"""
        WITH firsts AS (
            SELECT label, min(trial_id) AS trial_id FROM {view}
            WHERE profile = ? AND approach = ? AND sensor = ? AND filter = ?
              AND trial_id IN (SELECT DISTINCT trial_id FROM trajectories)
            GROUP BY label)
        SELECT f.label, t.x0_m AS r0x, t.y0_m AS r0y, t.z0_m AS r0z, j.*
        FROM trajectories j JOIN firsts f ON j.trial_id = f.trial_id JOIN {view} t ON t.trial_id = f.trial_id
        ORDER BY j.trial_id, j.t_s
    """
    res = con.execute(q, [profile, approach, sensor, filt]).fetchnumpy()
    labels = np.asarray(res["label"]).astype(str)
    out = {}
    for lab in dict.fromkeys(labels.tolist()):
        m = labels == lab
        tr = {c: np.asarray(v)[m] for c, v in res.items() if c not in ("label", "r0x", "r0y", "r0z")}
        tr["r0_m"] = np.array([res["r0x"][m][0], res["r0y"][m][0], res["r0z"][m][0]], dtype=np.float64)
        out[lab] = tr
    return out


def label_speed_profiles(trajs: dict[str, dict], approach: str, title: str) -> PNG | None:
    """Total speed against distance to the docking port, one line per label (its first stored trial)."""
    if not trajs:
        return None
    colours = label_colours(list(trajs))
    port = APPROACH_PORTS_M.get(approach, PORT_RBAR_M)
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    drawn = []
    for lab, tr in trajs.items():
        speed = np.sqrt(tr["vx_mps"] ** 2 + tr["vy_mps"] ** 2 + tr["vz_mps"] ** 2) * 100
        ax.plot(_dist_to_port_cm(tr, port), speed, color=colours[lab], lw=1.2, label=lab)
        drawn.append(speed)
    lim = velocity_axis_limits(np.concatenate(drawn), nonnegative=True)
    if lim is not None:
        ax.set_ylim(*lim)
    ax.set_xlabel("distance to docking port (cm)")
    ax.set_ylabel("total velocity (cm/s)")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def navigation_errors(con, view: str, profile: str, approach: str) -> list[dict]:
    """RMS position error of the navigation estimate per (label, sensor, filter) of one profile and approach, over
    every trial whose trajectory the study recorded (the exact sensor left out: its error is zero).

    Each trial's RMS is over its recorded steps after the first fix; ``rms_m`` is the mean of the trials' RMS
    (each trial weighs the same), ``rms_m__ci95`` its 95 % percentile-bootstrap interval over the trials (None for
    one trial), ``rms_m__min``/``rms_m__max`` the least and largest trial's; ``n_trials``, ``n_steps`` what it is over.
    """
    try:
        cols = {r[0] for r in con.execute("DESCRIBE trajectories").fetchall()}
    except Exception:  # the study stored no trajectories
        return []
    if not {"est_x_m", "est_y_m", "est_z_m", "x_m", "y_m", "z_m"} <= cols:
        return []
    res = con.execute(f"""
        SELECT t.label, t.sensor, t.filter, j.trial_id, count(*) AS n_steps,
               sqrt(avg((j.est_x_m - j.x_m) ^ 2 + (j.est_y_m - j.y_m) ^ 2 + (j.est_z_m - j.z_m) ^ 2)) AS rms_m
        FROM trajectories j JOIN {view} t ON j.trial_id = t.trial_id
        WHERE t.profile = ? AND t.approach = ? AND t.sensor <> 'exact' AND NOT isnan(j.est_x_m)
        GROUP BY ALL ORDER BY t.label, t.sensor, t.filter, j.trial_id""", [profile, approach]).fetchall()
    per_cell: dict[tuple, list] = {}
    for label, sensor, filt, _, n_steps, rms in res:
        per_cell.setdefault((label, sensor, filt), []).append((n_steps, rms))
    out = []
    for (label, sensor, filt), trials in per_cell.items():
        rms = np.array([r for _, r in trials], dtype=np.float64)
        # a percentile bootstrap: the trials' RMS errors are positive and skewed (one bad trial can be ten times the
        # rest), where a symmetric t interval would reach below zero; seeded by the cell, so a rebuilt report is the same
        rng = np.random.default_rng([zlib.crc32(f"{profile}|{approach}|{label}|{sensor}|{filt}".encode())])
        ci = bootstrap_mean_interval(rms, rng)
        out.append({"label": label, "sensor": sensor, "filter": filt, "n_trials": len(trials), "n_steps": sum(n for n, _ in trials),
                    "rms_m": float(rms.mean()), "rms_m__ci95": None if ci is None else list(ci),
                    "rms_m__min": float(rms.min()), "rms_m__max": float(rms.max())})
    return out


def navigation_error_figure(rows: list[dict], title: str) -> PNG | None:
    """Mean RMS position error per sensor/filter with its 95 % interval over the recorded trials, one point per label
    marked with its number of trials (on a log axis where the errors span more than `NAV_LOG_SPAN`); None without a row."""
    filters = {"none": 0, "kalman": 1, "cw-kalman": 2}  # simplest first, fused sensors last
    cells = sorted(dict.fromkeys((r["sensor"], r["filter"]) for r in rows),
                   key=lambda c: (c[0].count("+"), c[0], filters.get(c[1], 3), c[1]))
    labels = list(dict.fromkeys(r["label"] for r in rows))
    if not cells:
        return None
    colours = label_colours(labels)
    step = 0.8 / len(labels)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(cells) + 2), 3.8))
    by = {(r["label"], r["sensor"], r["filter"]): r for r in rows}
    for i, lab in enumerate(labels):
        xs, ys, lo, hi, ns = [], [], [], [], []
        for k, c in enumerate(cells):
            r = by.get((lab, *c))
            if r is None:
                continue
            mean = r["rms_m"] * 100
            ci = r["rms_m__ci95"]
            xs.append(k + (i - (len(labels) - 1) / 2) * step)
            ys.append(mean)
            lo.append(0.0 if ci is None else mean - max(ci[0] * 100, 1e-9))
            hi.append(0.0 if ci is None else ci[1] * 100 - mean)
            ns.append(r["n_trials"])
        ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o", ms=5, capsize=3, color=colours[lab], label=lab)
        for x, y, n in zip(xs, ys, ns):
            ax.annotate(f"n={n}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=6, color=colours[lab])
    values = [r["rms_m"] * 100 for r in rows if r["rms_m"] > 0]
    if values and max(values) / min(values) > NAV_LOG_SPAN:
        ax.set_yscale("log")
    else:
        ax.set_ylim(bottom=0)
    ax.set_xticks(range(len(cells)), [s if f == "none" else f"{s}+{f}" for s, f in cells], fontsize=8)
    ax.set_xlim(-0.6, len(cells) - 0.4)
    ax.set_ylabel("RMS position error (cm)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=min(6, len(labels)), loc="upper center", bbox_to_anchor=(0.5, -0.12))
    return _png(fig)


PARETO_NAMED_ICS = 6
"""With at most this many initial conditions, the cell-means front figure names each point's."""
BINNED_LOG_SPAN = 10.0
"""The binned fuel figure uses a log axis where its largest bin mean is more than this times its least."""
NAV_LOG_SPAN = 30.0
"""The navigation-error figure uses a log axis where its largest mean error is more than this times its least."""


def cell_means_pareto(points: list[dict], title: str) -> PNG | None:
    """Mean fuel against mean time of each cell (docked trials) with 95 % intervals, and each initial-condition group's
    Pareto front over its labels' means (filled markers, joined by a line; hollow: beaten in both by another label).

    `points` is [{"label", "ic_label", "time_s", "time_s__ci95", "fuel_l1_cm_s", "fuel_l1_cm_s__ci95", "on_front"}].
    """
    if not points:
        return None
    labels = list(dict.fromkeys(p["label"] for p in points))
    colours = label_colours(labels)
    ics = list(dict.fromkeys(p["ic_label"] for p in points))
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    if 1 < len(ics) <= PARETO_NAMED_ICS:  # few starting states: name each point's
        for p in points:
            ax.annotate(p["ic_label"], (p["time_s"], p["fuel_l1_cm_s"]), textcoords="offset points", xytext=(4, 4), fontsize=6,
                        color="#555555")
    for ic in ics:
        front = sorted((p for p in points if p["ic_label"] == ic and p["on_front"]), key=lambda p: p["time_s"])
        if len(front) > 1:
            ax.plot([p["time_s"] for p in front], [p["fuel_l1_cm_s"] for p in front], "-", color="#888888", lw=0.8, zorder=1)
    for lab in labels:
        mine = [p for p in points if p["label"] == lab]
        for p in mine:
            t, f = p["time_s"], p["fuel_l1_cm_s"]
            tci, fci = p["time_s__ci95"], p["fuel_l1_cm_s__ci95"]
            ax.errorbar(t, f, xerr=None if tci is None else [[t - tci[0]], [tci[1] - t]],
                        yerr=None if fci is None else [[f - fci[0]], [fci[1] - f]], fmt="none", ecolor=colours[lab], lw=0.8,
                        alpha=0.7, zorder=2)
            ax.plot(t, f, "o", ms=5, color=colours[lab], mfc=colours[lab] if p["on_front"] else "white", zorder=3)
        ax.plot([], [], "o", color=colours[lab], label=f"{lab}: on {sum(p['on_front'] for p in mine)} of {len(mine)} fronts")
    ax.set_xlabel("mean time (s), docked trials")
    ax.set_ylabel("mean fuel, L1 (cm/s), docked trials")
    ax.margins(0.08)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=min(3, len(labels)))
    ax.set_title(title, fontsize=10)
    return _png(fig)


def binned_effects(entries: list[dict], quantity: str, title: str) -> PNG | None:
    """Capture rate (`quantity` = "capture_rate") or mean fuel ("fuel_l1_cm_s") per bin of each drawn input, with 95 %
    intervals: one panel per input (`proxops.report.dispersion.parameter_effects`'s entries of one group), one line per
    label, each point at its bin's median value."""
    if not entries:
        return None
    labels = list(dict.fromkeys(lab for e in entries for lab in e["labels"]))
    colours = label_colours(labels)
    ncols = min(4, len(entries))
    nrows = -(-len(entries) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 2.7 * nrows), squeeze=False, layout="tight")
    for ax, e in zip(axes.flat, entries):
        for lab, bins in e["labels"].items():
            got = [b for b in bins if b[quantity] is not None]
            if not got:
                continue
            x = np.array([b["centre"] for b in got])
            y = np.array([b[quantity] for b in got]) * (100 if quantity == "capture_rate" else 1)
            ci = [b[quantity + "_ci95" if quantity == "capture_rate" else quantity + "__ci95"] for b in got]
            scale = 100 if quantity == "capture_rate" else 1
            lo = [0.0 if c is None else yi - c[0] * scale for yi, c in zip(y, ci)]
            hi = [0.0 if c is None else c[1] * scale - yi for yi, c in zip(y, ci)]
            ax.errorbar(x, y, yerr=[lo, hi], fmt="-o", ms=3, lw=1.1, capsize=2, color=colours[lab], label=lab)
        for edge in e["edges"][1:-1]:
            ax.axvline(edge, color="#dddddd", lw=0.6, zorder=0)
        ax.set_xlabel(e["title"], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, axis="y")
        if quantity == "capture_rate":
            ax.set_ylim(-3, 103)
        else:
            means = [b[quantity] for bins in e["labels"].values() for b in bins if b[quantity] is not None and b[quantity] > 0]
            if means and max(means) / min(means) > BINNED_LOG_SPAN:  # labels far apart: each keeps its own trend visible
                ax.set_yscale("log")
    for ax in axes.flat[len(entries):]:
        ax.set_visible(False)
    axes[0][0].set_ylabel("capture rate (%)" if quantity == "capture_rate" else "mean fuel, L1 (cm/s), docked", fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


def sweep_figure(entries: list[dict], title: str) -> PNG | None:
    """Capture rate and each `proxops.report.sweep.SWEEP_METRICS` mean against the swept value, with 95 % intervals:
    one row of panels per swept name (`sweep_effects`'s entries of one comparison), one line per series; a name
    with values that are not all numbers gets one evenly spaced, named tick per value."""
    from proxops.report.sweep import SWEEP_METRICS

    if not entries:
        return None
    quantities = [("capture_rate", "capture rate (%)"), *((m, _SWEEP_TITLES.get(m, m)) for m in SWEEP_METRICS)]
    fig, axes = plt.subplots(len(entries), len(quantities), figsize=(3.2 * len(quantities), 2.7 * len(entries)),
                             squeeze=False, layout="tight")
    colours = label_colours(list(dict.fromkeys(s for e in entries for s in e["series"])))
    for row, e in zip(axes, entries):
        ticks = list(dict.fromkeys(p["value"] for pts in e["series"].values() for p in pts))
        for ax, (q, qtitle) in zip(row, quantities):
            scale = 100.0 if q == "capture_rate" else 1.0
            ci_key = "capture_rate_ci95" if q == "capture_rate" else q + "__ci95"
            for lab, pts in e["series"].items():
                got = [p for p in pts if p[q] is not None]
                if not got:
                    continue
                x = [p["value"] if e["numeric"] else ticks.index(p["value"]) for p in got]
                y = np.array([p[q] for p in got]) * scale
                lo = [0.0 if p[ci_key] is None else yi - p[ci_key][0] * scale for yi, p in zip(y, got)]
                hi = [0.0 if p[ci_key] is None else p[ci_key][1] * scale - yi for yi, p in zip(y, got)]
                ax.errorbar(x, y, yerr=[lo, hi], fmt="-o", ms=3, lw=1.1, capsize=2, color=colours[lab], label=lab)
            if not e["numeric"]:
                ax.set_xticks(range(len(ticks)), [str(t) for t in ticks])
            ax.set_xlabel(e["name"], fontsize=8)
            ax.set_ylabel(qtitle, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if q == "capture_rate":
                ax.set_ylim(-3, 103)
        row[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _png(fig)


_SWEEP_TITLES = {"fuel_l1_cm_s": "mean fuel, L1 (cm/s), docked", "time_s": "mean time (s), docked",
                 "contact_speed_l2_cm_s": "mean contact speed (cm/s), docked"}


_AXIS_NAMES = ("x, radial (m)", "y, along-track (m)", "z, cross-track (m)")


def _cone_outline(port_m: np.ndarray, axis: np.ndarray, side: np.ndarray, cone_deg: float, range_m: float) -> np.ndarray:
    """(k, 3) points of the corridor's outline in the plane of `axis` and `side`: the two edges from the port out to
    `range_m` and the arc between them."""
    half = math.radians(cone_deg)
    arc = np.linspace(-half, half, 41)
    rim = port_m + range_m * (np.cos(arc)[:, None] * axis + np.sin(arc)[:, None] * side)
    return np.vstack([port_m, rim, port_m])


def approach_figure(groups: list[dict], geometry: dict, title: str) -> PNG | None:
    """The trajectories of each start group in the LVLH planes, with the hold point, the drawn states' box, the
    approach corridor and the keep-out sphere; one row per group: in-plane (y, x), cross-track (docking axis, z) and a
    close-up of the port (in-plane, equal scales).

    `groups`: [{"name", "approach", "hold_point_m" (3,), "half_width_m" (3,) or None, "port_m" (3,),
    "paths": {label: (k, 3) m}}]; `geometry`: `proxops.report.starts.safety_geometry`'s dict.
    """
    groups = [g for g in groups if g["paths"]]
    if not groups:
        return None
    labels = list(dict.fromkeys(lab for g in groups for lab in g["paths"]))
    colours = label_colours(labels)
    fig, axes = plt.subplots(len(groups), 3, figsize=(13.0, 3.6 * len(groups)), squeeze=False)
    for row, g in zip(axes, groups):
        port = np.asarray(g["port_m"], dtype=np.float64)
        axis = port / np.linalg.norm(port)
        along = int(np.argmax(np.abs(axis)))
        panels = ((row[0], 1, 0, 1 - along if along < 2 else 0, "in-plane"),
                  (row[1], along, 2, 2, "cross-track"),
                  (row[2], 1, 0, 1 - along if along < 2 else 0, "near the port"))
        for ax, h, v, side_k, kind in panels:
            side = np.zeros(3)
            side[side_k] = 1.0
            _approach_panel(ax, g, geometry, port, axis, side, (h, v), colours, close=kind == "near the port")
            ax.set_xlabel(_AXIS_NAMES[h])
            ax.set_ylabel(_AXIS_NAMES[v])
            ax.set_title(f"{g['name']} ({g['approach']}): {kind}", fontsize=9)
            ax.grid(alpha=0.3)
    handles = [plt.Line2D([], [], color=colours[lab], lw=1.5) for lab in labels]
    extra = [plt.Line2D([], [], color="k", marker="*", ls="", ms=9), plt.Line2D([], [], color=CORRIDOR_COLOUR, lw=1.2, ls="--"),
             plt.Line2D([], [], color=KEEPOUT_COLOUR, lw=4, alpha=0.4)]
    fig.legend(handles + extra, labels + ["hold point (drawn states' box)", "approach corridor", "keep-out sphere"],
               loc="lower center", ncol=min(6, len(labels) + 3), fontsize=8, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.97))
    return _png(fig)


def _approach_panel(ax, g: dict, geometry: dict, port: np.ndarray, axis: np.ndarray, side: np.ndarray,
                    hv: tuple[int, int], colours: dict[str, str], close: bool) -> None:
    """One panel of `approach_figure`: the paths, the hold point and its box, the corridor, the keep-out sphere."""
    h, v = hv
    for lab, path in g["paths"].items():
        pts = path[np.linalg.norm(path - port, axis=1) < NEAR_PORT_VIEW_M] if close else path
        if len(pts):
            ax.plot(pts[:, h], pts[:, v], color=colours[lab], lw=1.2)
            if not close:  # the start (in the close-up the path only enters the view)
                ax.plot(pts[:1, h], pts[:1, v], "o", color=colours[lab], ms=3)
    if geometry.get("cone_deg") and geometry.get("cone_range_m"):
        reach = min(geometry["cone_range_m"], NEAR_PORT_VIEW_M) if close else geometry["cone_range_m"]
        cone = _cone_outline(port, axis, side, geometry["cone_deg"], reach)
        ax.plot(cone[:, h], cone[:, v], color=CORRIDOR_COLOUR, lw=1.2, ls="--")
    r = geometry.get("keepout_radius_m")
    if r:
        ax.add_patch(plt.Circle((0.0, 0.0), r, fill=True, alpha=0.4, color=KEEPOUT_COLOUR, lw=1.2))
    if close:
        ax.plot(port[h], port[v], "+", color="k", ms=8)
        ax.set_xlim(-NEAR_PORT_VIEW_M, NEAR_PORT_VIEW_M)
        ax.set_ylim(-NEAR_PORT_VIEW_M, NEAR_PORT_VIEW_M)
        ax.set_aspect("equal")
        return
    c = np.asarray(g["hold_point_m"], dtype=np.float64)
    ax.plot(c[h], c[v], "*", color="k", ms=10)
    if g.get("half_width_m") is not None:
        w = np.asarray(g["half_width_m"], dtype=np.float64)
        ax.add_patch(plt.Rectangle((c[h] - w[h], c[v] - w[v]), 2 * w[h], 2 * w[v], fill=False, ec="k", lw=0.8, ls=":"))


NEAR_PORT_VIEW_M = 1.5
"""The half-width of the approach figure's close-up of the port, m."""
CORRIDOR_COLOUR, KEEPOUT_COLOUR = "#444444", "#e377c2"
"""The approach figure's corridor (dashed) and keep-out sphere (filled): colours no label takes (`PALETTE`)."""
