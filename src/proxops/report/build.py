"""Write a study folder's report.html (self-contained, figures embedded) and report.json."""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

import numpy as np

from proxops.io import write_atomic
from proxops.paper_data import TABLE_COLUMNS, TABLES_IC_CM
from proxops.report import figures
from proxops.report.stats import wilson_interval
from proxops.report.tables import (
    METRIC_BY_KEY,
    METRICS,
    PAIRED_METRICS,
    PAPER_ARCHS,
    VIEW,
    cell_stats,
    group_key,
    ic_label,
    is_dispersed,
    paired_differences,
    paper_cells,
    paper_tables,
    rankings,
    row_label,
)
from proxops.study import store

COLUMN_TITLES = {  # the paper's own column labels (Tables II-III)
    "time_s": "Time (s)",
    "fuel_l1_cm_s": "Fuel (cm/s)",
    "miss_yz_l1_cm": "Distance (cm)",
    "contact_speed_l1_cm_s": "Rate (cm/s)",
}
HEADLINE = ("fuel_l1_cm_s", "fuel_l2_cm_s", "time_s", "contact_speed_l1_cm_s", "closest_approach_cm")
"""Metrics in each comparison's headline table (the rest are in its distribution table)."""
DISTRIBUTION_FIGURE = (("fuel_l1_cm_s", "fuel, L1 (cm/s)"), ("time_s", "time (s)"), ("contact_speed_l1_cm_s", "contact speed, L1 (cm/s)"))

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ddd}h3{font-size:1.05em}h4{font-size:.98em}
table{border-collapse:collapse;margin:.6em 0;font-size:.86em}
th,td{border:1px solid #d4d4d4;padding:3px 7px;text-align:right}th{background:#f3f5f8}
td.l,th.l{text-align:left}.paper{color:#666}.bad{color:#b00020;font-weight:600}.ok{color:#1b7f3b}
.meta{color:#555;font-size:.9em}img{max-width:100%;border:1px solid #eee;margin:.4em 0}
details summary{cursor:pointer;color:#1f5fa8}
"""


def _fmt(v, nd=2):
    if v is None:
        return "&ndash;"
    return f"{v:.{nd}f}"


def _mse(c: dict, key: str, nd=2) -> str:
    """Mean &plusmn; standard error of a cell's metric."""
    se = c[key + "__se"]
    return _fmt(c[key], nd) + ("" if se is None else f" &plusmn; {se:.{nd}f}")


def _ci(lo_hi, pct=True) -> str:
    if lo_hi is None:
        return "&ndash;"
    lo, hi = lo_hi
    return f"[{lo:.0%}, {hi:.0%}]" if pct else f"[{lo:.2f}, {hi:.2f}]"


def _esc(s) -> str:
    """Any text from the manifest, the study or the rows, as HTML text (quotes included)."""
    return html.escape(str(s))


def _count(n) -> str:
    """A count with thousands separators (a forged non-number as its text, escaped by the caller)."""
    return f"{n:,}" if isinstance(n, int) else str(n)


def _sensor(c: dict) -> str:
    return row_label(c["sensor"], c["filter"])


def _cell(e, nd=2):
    """Our value with standard error, the paper's value, and the difference."""
    if e is None:
        return "<td></td><td></td><td></td>"
    se = "" if e["stderr"] is None else f" &plusmn; {e['stderr']:.{nd}f}"
    return f"<td>{_fmt(e['value'], nd)}{se}</td><td class='paper'>{_fmt(e['paper'], nd)}</td><td>{_fmt(e['diff'], nd)}</td>"


def _table_i_html(t1: dict) -> str:
    archs = [a for a in PAPER_ARCHS if any(f"{a}_time_s" in row for row in t1.values())]
    head = (
        "<tr><th class='l' rowspan=2>x, y, z (cm)</th>" + "".join(f"<th colspan=6>{_esc(a.capitalize())}</th>" for a in archs) + "</tr><tr>"
        + "<th>Time (s)</th><th>paper</th><th>diff</th><th>Fuel (cm/s)</th><th>paper</th><th>diff</th>" * len(archs)
        + "</tr>"
    )
    rows = []
    for ic, row in t1.items():
        cells = "".join(_cell(row.get(f"{a}_{c}")) for a in archs for c in ("time_s", "fuel_l1_cm_s"))
        rows.append(f"<tr><td class='l'>{_esc(ic)}</td>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _table_ii_html(t: dict) -> str:
    head = "<tr><th class='l'>Sensor</th><th>n</th><th>capture</th>" + "".join(
        f"<th>{COLUMN_TITLES[c]}</th><th>paper</th><th>diff</th>" for c in TABLE_COLUMNS
    ) + "</tr>"
    rows = []
    for label, row in t.items():
        cells = "".join(_cell(row[c]) for c in TABLE_COLUMNS)
        rows.append(f"<tr><td class='l'>{_esc(label)}</td><td>{_esc(row['n_trials'])}</td><td>{row['capture_rate']:.0%}</td>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _label_cell(c: dict, show_arch: bool) -> str:
    arch = f"<td class='l'>{_esc(c['arch'])}</td>" if show_arch else ""
    return f"<td class='l'>{_esc(c['label'])}</td>{arch}"


def _outcome_cells(c: dict) -> str:
    cls = "ok" if c["capture_rate"] == 1 else "bad"
    return (f"<td>{c['n_trials']}</td><td class='{cls}'>{c['capture_rate']:.0%}</td><td>{_ci(c['capture_rate_ci95'])}</td>"
            f"<td>{c['n_docked']}</td><td>{c['n_keepout']}</td><td>{c['n_hard_contact']}</td><td>{c['n_timeout']}</td>"
            f"<td>{c['n_diverged']}</td>")


OUTCOME_HEAD = ("<th>n</th><th>capture</th><th>95 % interval</th><th>docked</th><th>keep-out</th><th>hard contact</th>"
                "<th>timeout</th><th>diverged</th>")


def _headline_html(cells: list[dict], show_ic: bool, show_arch: bool) -> str:
    head = ("<tr>" + ("<th class='l'>x, y, z (cm)</th>" if show_ic else "") + "<th class='l'>label</th>"
            + ("<th class='l'>arch</th>" if show_arch else "") + OUTCOME_HEAD
            + "".join(f"<th>{_esc(METRIC_BY_KEY[k].title)}</th>" for k in HEADLINE) + "</tr>")
    rows = []
    for c in cells:
        ic = f"<td class='l'>{_esc(c['ic_label'])}</td>" if show_ic else ""
        rows.append(f"<tr>{ic}{_label_cell(c, show_arch)}{_outcome_cells(c)}" + "".join(f"<td>{_mse(c, k)}</td>" for k in HEADLINE) + "</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _ranking_html(rank: dict, pooled: bool) -> str:
    """Labels in rank order (capture rate, then fuel), each metric's mean with its 95 % interval and its rank."""
    titles = {"fuel_l1_cm_s": "fuel, L1 (cm/s)", "time_s": "time (s)", "contact_speed_l2_cm_s": "contact speed, L2 (cm/s)"}
    head = ("<tr><th>rank</th><th class='l'>label</th><th>n</th><th>capture (95 % interval)</th>"
            + "".join(f"<th>{t}: mean (95 % interval)</th>" for t in titles.values()) + "</tr>")
    rows = []
    for r in rank["rows"]:
        cap = f"{r['capture_rate']:.0%} {_ci(r['capture_rate_ci95'])} <span class='meta'>#{r['capture_rate__rank']}</span>"
        vals = "".join(f"<td>{_fmt(r[k])} {_ci(r[k + '__ci95'], pct=False) if r[k + '__ci95'] else ''} "
                       f"<span class='meta'>#{r[k + '__rank']}</span></td>" for k in titles)
        rows.append(f"<tr><td>{r['rank']}</td><td class='l'>{_esc(r['label'])}</td><td>{r['n_trials']}</td><td>{cap}</td>{vals}</tr>")
    what = "pooled over every initial condition of the group" if pooled else "over the group's trials"
    return (f"<p>Ranking, {what} (means over docked trials; #n: the label's rank in that column, 1 = best):</p>"
            f"<table>{head}{''.join(rows)}</table>")


def _distribution_html(cells: list[dict], show_ic: bool) -> str:
    head = ("<tr>" + ("<th class='l'>x, y, z (cm)</th>" if show_ic else "")
            + "<th class='l'>label</th><th class='l'>metric</th><th>n</th><th>mean &plusmn; se</th><th>sd</th>"
            "<th>p05</th><th>p50</th><th>p95</th><th>max</th></tr>")
    rows = []
    for c in cells:
        for m in METRICS:
            ic = f"<td class='l'>{_esc(c['ic_label'])}</td>" if show_ic else ""
            n = c["n_trials"] if m.all_trials else c["n_docked"]
            stats = "".join(f"<td>{_fmt(c[m.key + s])}</td>" for s in ("__sd", "__p05", "__p50", "__p95", "__max"))
            over = ", all trials" if m.all_trials else ""
            rows.append(f"<tr>{ic}<td class='l'>{_esc(c['label'])}</td><td class='l'>{_esc(m.title)}{over}</td><td>{n}</td>"
                        f"<td>{_mse(c, m.key)}</td>{stats}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _paired_html(pairs: list[dict], show_ic: bool) -> str:
    head = ("<tr>" + ("<th class='l'>x, y, z (cm)</th>" if show_ic else "")
            + "<th class='l'>difference</th><th>common draws</th><th>both docked</th><th>only first docked</th><th>only second docked</th>"
            + "".join(f"<th>{_esc(METRIC_BY_KEY[k].title)}: mean</th><th>95 % interval</th>" for k in PAIRED_METRICS) + "</tr>")
    rows = []
    for p in pairs:
        ic = f"<td class='l'>{_esc(p['ic_label'])}</td>" if show_ic else ""
        diffs = "".join(f"<td>{_fmt(p[k]['mean'])}</td><td>{_ci(p[k]['ci95'], pct=False)}</td>" for k in PAIRED_METRICS)
        rows.append(f"<tr>{ic}<td class='l'>{_esc(p['label_b'])} &minus; {_esc(p['label_a'])}</td><td>{p['n_common']}</td>"
                    f"<td>{p['n_both_docked']}</td><td>{p['n_only_a_docked']}</td><td>{p['n_only_b_docked']}</td>{diffs}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _cells_html(cells: list[dict]) -> str:
    head = (
        "<tr><th class='l'>profile</th><th class='l'>label</th><th class='l'>arch</th><th class='l'>sensor</th><th class='l'>approach</th>"
        "<th class='l'>x, y, z (cm)</th>" + OUTCOME_HEAD
        + "".join(f"<th>{_esc(m.title)}</th>" for m in METRICS) + "</tr>"
    )
    rows = []
    for c in cells:
        rows.append(
            f"<tr><td class='l'>{_esc(c['profile'])}</td>{_label_cell(c, True)}<td class='l'>{_esc(_sensor(c))}</td>"
            f"<td class='l'>{_esc(c['approach'])}</td><td class='l'>{_esc(c['ic_label'])}</td>{_outcome_cells(c)}"
            + "".join(f"<td>{_mse(c, m.key)}</td>" for m in METRICS) + "</tr>"
        )
    return f"<table>{head}{''.join(rows)}</table>"


def _img(title: str, png: figures.PNG) -> str:
    b64 = base64.b64encode(bytes(png)).decode()
    return f"<h4>{_esc(title)}</h4><img alt='{_esc(title)}' src='data:image/png;base64,{b64}'>"


FIGURE_IC_CM = (254.0, 127.0, 94.0)
"""The initial condition of the paper's Figs. 9-12."""

APPROACH_AXES = {"rbar": ((0, "x (approach axis, cm)"), (1, "y (lateral axis, cm)")),
                 "vbar": ((1, "y (approach axis, cm)"), (0, "x (lateral axis, cm)"))}
"""Initial-position map axes per approach: (component index, title) for the horizontal and vertical axes."""


def _camera_characterisation(root: Path, profile: str = "physical") -> Path | None:
    """The camera's error sweep (Fig. 7) of `profile`'s camera into ``root/camera/``: both pipelines, image
    formation off and on; None where no EGL context can be made."""
    try:
        from proxops import profiles
        from proxops.truth.camera.figures import camera_errors

        return Path(camera_errors(root / "camera", profile=profiles.get(profile))["png"])
    except RuntimeError:  # no EGL/GL on this machine: the report goes without the figure
        return None


def dispersed_parameters(con) -> dict[str, dict[str, float]]:
    """{name: {"min", "max"}} of every ``param__<name>`` column of the trials (model parameters drawn per trial)."""
    names = [r[0] for r in con.execute("DESCRIBE trials").fetchall() if r[0].startswith(store.PARAM_PREFIX)]
    if not names:
        return {}
    row = con.execute("SELECT " + ", ".join(f'min("{c}"), max("{c}")' for c in names) + " FROM trials").fetchone()
    return {c[len(store.PARAM_PREFIX):]: {"min": float(row[2 * i]), "max": float(row[2 * i + 1])} for i, c in enumerate(names)}


def _group_samples(con, profile: str, approach: str, sensor: str, filt: str) -> dict[str, dict[str, np.ndarray]]:
    """Every trial of one (profile, approach, sensor, filter), split by label: the figures' inputs."""
    res = con.execute(
        f"""SELECT label, outcome_name, collision_reason, fuel_l1_mps * 100 AS fuel_l1_cm_s, time_s,
                   contact_speed_l1_mps * 100 AS contact_speed_l1_cm_s, x0_m, y0_m, z0_m
            FROM {VIEW} WHERE profile = ? AND approach = ? AND sensor = ? AND filter = ? ORDER BY trial_id""",
        [profile, approach, sensor, filt]).fetchnumpy()
    labels = np.asarray(res["label"]).astype(str)
    out = {}
    for lab in dict.fromkeys(labels.tolist()):
        m = labels == lab
        d = {k: np.asarray(v)[m] for k, v in res.items() if k != "label"}
        for k in ("fuel_l1_cm_s", "time_s", "contact_speed_l1_cm_s", "x0_m", "y0_m", "z0_m"):
            d[k] = np.asarray(d[k], dtype=np.float64)
        out[lab] = d
    return out


"""Trials columns of per-trial (dispersed) model parameters: ``param__<name>``."""
CAPTURE_FIGURE_MAX_ICS = 6
"""With more initial conditions than this, the capture-rate figure pools them per label."""


def comparison_figures(con, group_cells: list[dict], dispersed: bool) -> list[tuple[str, bytes]]:
    """Capture rates, distributions, fuel-time fronts (and the dispersion map) of one (profile, approach, sensor)."""
    c0 = group_cells[0]
    where = f"{c0['profile']}, {c0['approach']}, {_sensor(c0)}"
    n_ics = len({c["ic_group"] for c in group_cells})
    pooled = "" if n_ics == 1 else f", pooled over {n_ics} initial conditions"
    labels = list(dict.fromkeys(c["label"] for c in group_cells))
    samples = _group_samples(con, c0["profile"], c0["approach"], c0["sensor"], c0["filter"])
    samples = {lab: samples[lab] for lab in labels if lab in samples}
    out = []
    if n_ics <= CAPTURE_FIGURE_MAX_ICS:
        rows = [(c["label"] if n_ics == 1 else f"{c['label']}, {c['ic_label']}", c["label"], c["capture_rate"], c["capture_rate_ci95"])
                for c in group_cells]
        capture_pooled = ""
    else:  # one row per label over all its initial conditions; the headline table has each one
        rows = []
        for lab in labels:
            k = sum(c["n_docked"] for c in group_cells if c["label"] == lab)
            n = sum(c["n_trials"] for c in group_cells if c["label"] == lab)
            rows.append((lab, lab, k / n, wilson_interval(k, n)))
        capture_pooled = pooled
    png = figures.capture_rates(rows, f"capture rate, {where}{capture_pooled}")
    if png is not None:
        out.append((f"Capture rate with 95 % interval per label ({where}{capture_pooled})", png))
    docked = {lab: {k: s[k][s["outcome_name"] == "docked"] for k in ("fuel_l1_cm_s", "time_s", "contact_speed_l1_cm_s")}
              for lab, s in samples.items()}
    png = figures.distributions(docked, list(DISTRIBUTION_FIGURE), f"docked trials, {where}{pooled}")
    if png is not None:
        out.append((f"Distributions of fuel, time and contact speed per label ({where}{pooled})", png))
    png = figures.fuel_time_pareto(docked, f"fuel against time, docked trials, {where}{pooled}")
    if png is not None:
        out.append((f"Fuel against time with each label's Pareto front ({where}{pooled})", png))
    trajs = figures.load_label_trajectories(con, VIEW, c0["profile"], c0["approach"], c0["sensor"], c0["filter"])
    trajs = {lab: trajs[lab] for lab in labels if lab in trajs}
    if trajs:
        r0_cm = next(iter(trajs.values()))["r0_m"] * 100
        ic = ic_label(*(round(float(v), 6) + 0.0 for v in r0_cm))
        png = figures.label_speed_profiles(trajs, c0["approach"], f"total velocity, first stored trial per label, {where}, IC {ic} cm")
        if png is not None:
            out.append((f"Speed against distance to the port, first stored trial per label ({where}, IC {ic} cm)", png))
    if dispersed:
        (ia, ta), (ib, tb) = APPROACH_AXES.get(c0["approach"], APPROACH_AXES["rbar"])
        points = {}
        for lab, s in samples.items():
            r0_cm = np.stack([s["x0_m"], s["y0_m"], s["z0_m"]], axis=1) * 100
            outcome = np.where(s["outcome_name"] == "collision", s["collision_reason"], s["outcome_name"]).astype(str)
            outcome = np.where(outcome == "", "collision", outcome)
            points[lab] = {"a_cm": r0_cm[:, ia], "b_cm": r0_cm[:, ib], "fuel_l1_cm_s": s["fuel_l1_cm_s"], "outcome": outcome}
        png = figures.dispersion_map(points, (ta, tb), f"outcome and fuel over the initial positions, {where}")
        if png is not None:
            out.append((f"Outcome and fuel over the drawn initial positions ({where})", png))
    return out


PROFILE_NOTES = {
    "paper": "The <code>paper</code> profile: the model as the paper describes it, which reproduces its published tables "
             "(docs/model.md).",
    "physical": "The <code>physical</code> profile: full CW dynamics, controllers see only estimates, Euclidean capture "
                "within 1.0 cm at no more than 3.00 cm/s. It is not meant to match the paper; the difference is the finding.",
}


def build_report(root: Path, workers: int | None = None) -> tuple[Path, Path]:
    """Write ``root/report.html`` and ``root/report.json``; returns their paths.

    The figures are drawn by `workers` processes (`figures.rendering_pool`: by default one per
    core, at most four; 1 draws them here) while the tables are computed; the files are the same.
    """
    with figures.rendering_pool(workers):
        return _build_report(Path(root))


def _build_report(root: Path) -> tuple[Path, Path]:
    manifest = store.read_manifest(root)
    st = manifest["study"]
    dispersed = is_dispersed(st)
    con = store.connect(root)
    cells = cell_stats(con, st)
    ranked = {(r["profile"], r["approach"], r["sensor"], r["filter"]): r for r in rankings(con, st)}
    tables = paper_tables(cells, st)
    n_rows = con.execute("SELECT count(*) FROM trials").fetchone()[0]
    parameters = dispersed_parameters(con)
    outcome_totals = dict(con.execute("SELECT outcome_name, count(*) FROM trials GROUP BY ALL ORDER BY ALL").fetchall())
    complete = n_rows == manifest["n_trials"]

    # the paper's figures use the trial from (254, 127, 94) cm; else the first IC with stored trajectories
    stored_ics = [tuple(float(v) for v in ic) for ic in (st.get("trajectory_ics_cm") or [])]
    fig_ic = FIGURE_IC_CM if FIGURE_IC_CM in stored_ics or not stored_ics else stored_ics[0]
    paper_profiles = {c["profile"] for c in paper_cells(cells, st)}
    paper_figs = {}
    for profile in sorted(paper_profiles):
        trajs = figures.load_sample_trajectories(con, profile, fig_ic)
        paper_figs[profile] = figures.paper_figures(trajs, ic_label(*fig_ic))

    groups: dict[tuple, list[dict]] = {}  # (profile, approach, sensor, filter) -> cells, in order
    for c in cells:
        groups.setdefault(group_key(c)[:4], []).append(c)
    comp_figs = {g: comparison_figures(con, gc, dispersed) for g, gc in groups.items()}
    nav_errors, nav_figs = [], {}
    for profile, approach in sorted({(c["profile"], c["approach"]) for c in cells}):
        rows = figures.navigation_errors(con, VIEW, profile, approach)
        nav_errors += [{"profile": profile, "approach": approach} | r for r in rows]
        png = figures.navigation_error_figure(rows, f"navigation error of the stored trajectories, {profile}, {approach}")
        if png is not None:
            nav_figs.setdefault(profile, []).append((f"Navigation error per sensor and filter ({profile}, {approach})", png))
    paired = paired_differences(con, st)  # after the figures: computed while the pool draws them
    pairs_by_group: dict[tuple, list[dict]] = {}
    for p in paired["pairs"]:
        pairs_by_group.setdefault((p["profile"], p["approach"], p["sensor"], p["filter"]), []).append(p)

    camera_fig = None
    if any("camera" in c["sensor"] for c in cells):
        camera_fig = _camera_characterisation(root, next(c["profile"] for c in cells if "camera" in c["sensor"]))

    profiles = list(dict.fromkeys(c["profile"] for c in cells))
    figure_titles = {p: [t for t, _ in paper_figs.get(p, [])] + [t for g, f in comp_figs.items() if g[0] == p for t, _ in f]
                     for p in profiles}
    report = {
        "study": st["name"],
        "digest": manifest["digest"],
        "complete": complete,
        "n_trials": n_rows,
        "n_trials_planned": manifest["n_trials"],
        "outcomes": outcome_totals,
        "dispersed": dispersed,
        "parameters": parameters,
        "tables": tables,
        "cells": cells,
        "paired": paired["pairs"],
        "ranking": list(ranked.values()),
        "navigation_error": nav_errors,
        "paired_note": paired["note"],
        "environment": manifest["environment"],
        "figures": figure_titles,
        "camera_characterisation": None if camera_fig is None else str(camera_fig.relative_to(root)),
        "generated_unix_s": time.time(),
    }
    js_path = root / "report.json"
    store.write_json_atomic(js_path, report)

    env = manifest["environment"]
    approaches = ", ".join(dict.fromkeys(c["approach"] for c in cells))
    ic_desc = (f"initial states drawn by the {_esc(st['ics']['sampler'])} sampler" if dispersed
               else f"{len({c['ic_group'] for c in cells})} grid initial condition(s)")
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>proxops report: {_esc(st['name'])}</title><style>{CSS}</style></head><body>",
        f"<h1>proxops study <em>{_esc(st['name'])}</em></h1>",
        f"<p class='meta'>{n_rows:,} of {_esc(_count(manifest['n_trials']))} trials{'' if complete else ' (incomplete: resume the study to finish)'}; "
        f"profiles {_esc(', '.join(profiles))}; labels {_esc(', '.join(dict.fromkeys(c['label'] for c in cells)))}; "
        f"approach {_esc(approaches)}; {ic_desc}; seed {_esc(st.get('seed'))}; digest {_esc(manifest['digest'])}.<br>"
        f"proxops {_esc(env['proxops'])}, numpy {_esc(env['numpy'])} ({_esc(env['blas'])}), {_esc(env['cpu'])}.</p>",
        ("" if not parameters else "<p class='meta'>Dispersed parameters (range over the trials): " + ", ".join(
            f"<code>{_esc(k)}</code> {v['min']:.4g} to {v['max']:.4g}" for k, v in parameters.items()) + ".</p>"),
        "<p>Outcomes: " + ", ".join(f"{_esc(k)} {v:,}" for k, v in outcome_totals.items()) + ". Means are over captured (docked) trials "
        "(closest approach: over all trials), &plusmn; one standard error; capture-rate intervals are Wilson 95 % score intervals. "
        "Paired differences compare two labels on the same initial state and noise draws.</p>",
    ]
    for profile in profiles:
        parts.append(f"<h2>Profile <code>{_esc(profile)}</code></h2>")
        if profile in PROFILE_NOTES:
            parts.append(f"<p>{PROFILE_NOTES[profile]}</p>")
        tabs = tables.get(profile)
        if tabs:
            parts.append("<p><span class='paper'>Grey</span> columns are the paper's published values, which it truncates "
                         "rather than rounds (2.53 stands for [2.53, 2.54)).</p>")
            if tabs["table_I"]:
                parts.append("<h3>Table I: exact sensor, noisy thrusters</h3>" + _table_i_html(tabs["table_I"]))
            ic = ic_label(*TABLES_IC_CM)
            if tabs["table_II"]:
                parts.append(f"<h3>Table II: deliberative, all sensors, IC {ic} cm</h3>" + _table_ii_html(tabs["table_II"]))
            if tabs["table_III"]:
                parts.append(f"<h3>Table III: reactive, all sensors, IC {ic} cm</h3>" + _table_ii_html(tabs["table_III"]))
        for title, png in paper_figs.get(profile, []):
            parts.append(_img(title, png))
        for g, gc in groups.items():
            if g[0] != profile:
                continue
            show_ic = not dispersed and len({c["ic_group"] for c in gc}) > 1
            show_arch = any(c["label"] != c["arch"] for c in gc)
            ic_text = "dispersed initial states" if dispersed else (f"IC {_esc(gc[0]['ic_label'])} cm" if not show_ic else "per initial condition")
            parts.append(f"<h3>Comparison: {_esc(g[1])} approach, sensor {_esc(_sensor(gc[0]))}, {ic_text}</h3>")
            rank = ranked.get(g[:4])
            if rank is not None and len(rank["rows"]) > 1:
                parts.append(_ranking_html(rank, pooled=show_ic))
            parts.append(_headline_html(gc, show_ic, show_arch))
            parts.append("<details><summary>distributions of every metric (sd, percentiles, max)</summary>"
                         + _distribution_html(gc, show_ic) + "</details>")
            if g in pairs_by_group:
                parts.append("<h4>Paired differences on common trials (bootstrap 95 % intervals)</h4>"
                             + _paired_html(pairs_by_group[g], show_ic))
            for title, png in comp_figs[g]:
                parts.append(_img(title, png))
        for title, png in nav_figs.get(profile, []):
            parts.append(_img(title, png) + "<p>RMS distance between the navigation estimate and the truth over every "
                         "stored step after the first fix (the trials each cell stored; the exact sensor's is zero).</p>")
    if paired["note"]:
        parts.append(f"<p class='meta'>No paired differences: {_esc(paired['note'])}.</p>")
    if camera_fig is not None:
        b64 = base64.b64encode(camera_fig.read_bytes()).decode()
        parts.append("<h2>Camera sensor: estimate error against range (Fig. 7)</h2>"
                     "<p>Rendered sweep over range and off-axis angle (<code>proxops camera-errors</code>): RMS error of "
                     "each pipeline (sub-pixel centroids with the size + offset estimate and with solvePnP, the "
                     "authors' circles) with the camera's image formation (noise, blur, background) off and on.</p>"
                     f"<img alt='camera error against range' src='data:image/png;base64,{b64}'>")
    parts.append("<h2>Every cell: capture rate, outcomes and means</h2><details><summary>show all cells</summary>"
                 + _cells_html(cells) + "</details>")
    parts.append("</body></html>")
    html_path = root / "report.html"
    text = "\n".join(parts)
    write_atomic(html_path, lambda tmp: Path(tmp).write_text(text))
    return html_path, js_path


def load_report(root: Path) -> dict:
    return json.loads((Path(root) / "report.json").read_text())
