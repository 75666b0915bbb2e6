"""The paper's Figs. 8-12 from a study's stored trajectories, as PNG bytes (matplotlib, Agg)."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from proxops.profiles import PORT_RBAR_M  # noqa: E402  (the figures show R-bar trials)

COLOURS = {"deliberative": "#1f5fa8", "reactive": "#d0621b"}
STYLES = {("exact", "none"): "-", ("laser", "none"): ":", ("laser", "kalman"): "--", ("camera", "none"): "-.", ("camera", "kalman"): (0, (5, 1))}


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def load_sample_trajectories(con, profile: str, ic_cm) -> dict:
    """The first stored trajectory of each (arch, sensor, filter) cell at one initial condition.

    Returns {(arch, sensor, filter): dict of column arrays}.
    """
    try:
        con.execute("SELECT 1 FROM trajectories LIMIT 1")
    except Exception:  # no trajectories view: the study stored none
        return {}
    x, y, z = ic_cm
    q = """
        WITH firsts AS (
            SELECT arch, sensor, filter, min(trial_id) AS trial_id FROM trials
            WHERE profile = ? AND approach = 'rbar' AND x0_cm = ? AND y0_cm = ? AND z0_cm = ?
              AND trial_id IN (SELECT DISTINCT trial FROM trajectories)
            GROUP BY ALL)
        SELECT f.arch, f.sensor, f.filter, j.* FROM trajectories j JOIN firsts f ON j.trial = f.trial_id
        ORDER BY j.trial, j.t_s
    """
    res = con.execute(q, [profile, x, y, z]).fetchnumpy()
    out = {}
    if len(res["trial"]) == 0:
        return out
    keys = list(zip(res["arch"], res["sensor"], res["filter"]))
    for key in dict.fromkeys(keys):
        m = np.array([k == key for k in keys])
        out[tuple(str(s) for s in key)] = {c: np.asarray(v)[m] for c, v in res.items() if c not in ("arch", "sensor", "filter")}
    return out


def _dist_to_port_cm(tr, port_m=PORT_RBAR_M):
    return np.sqrt((tr["x_m"] - port_m[0]) ** 2 + (tr["y_m"] - port_m[1]) ** 2 + (tr["z_m"] - port_m[2]) ** 2) * 100


def velocity_profiles(trajs: dict, which: list[tuple], quantity: str, title: str) -> bytes | None:
    """x-velocity (`quantity`="vx") or total speed ("speed") against distance to the port (Figs. 9-12)."""
    present = [k for k in which if k in trajs]
    if not present:
        return None
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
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
    ax.set_xlabel("distance to docking port (cm)")
    ax.set_ylabel("x-velocity (cm/s)" if quantity == "vx" else "total velocity (cm/s)")
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def sensor_error(trajs: dict, arch: str, sensor: str, title: str) -> bytes | None:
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
    ax.invert_xaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, markerscale=6)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def paper_figures(trajs: dict, ic_label: str) -> list[tuple[str, bytes]]:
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
