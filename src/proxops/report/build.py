"""Write a study folder's report.html (self-contained, figures embedded) and report.json."""

from __future__ import annotations

import base64
import html
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops.io import write_atomic
from proxops.paper_data import TABLE_COLUMNS, TABLES_IC_CM
from proxops.report import dispersion, figures, starts, sweep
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
    pareto_fronts,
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
HEADLINE = ("fuel_l1_cm_s", "fuel_l2_cm_s", "propellant_g", "time_s", "contact_speed_l1_cm_s", "closest_approach_cm")
"""Metrics in each comparison's headline table (the rest are in its distribution table)."""
DISTRIBUTION_FIGURE = (("fuel_l1_cm_s", "fuel, L1 (cm/s)"), ("time_s", "time (s)"), ("contact_speed_l1_cm_s", "contact speed, L1 (cm/s)"))

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1180px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ddd}h3{font-size:1.05em;margin-top:1.6em}h4{font-size:.98em}
.scroll{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;margin:.6em 0;font-size:.84em}
th,td{border:1px solid #d4d4d4;padding:2px 6px;text-align:right}th{background:#f3f5f8;font-weight:600}
td{white-space:nowrap}
td.l,th.l{text-align:left}.paper{color:#666}.bad{color:#b00020;font-weight:600}.ok{color:#1b7f3b}
.meta{color:#555;font-size:.9em}img{max-width:100%;border:1px solid #eee;margin:.4em 0}
details summary{cursor:pointer;color:#1f5fa8}
nav.toc{background:#f7f8fa;border:1px solid #e2e4e8;padding:.4em 1.2em;margin:1em 0;font-size:.9em}
nav.toc ul{margin:.2em 0;padding-left:1.2em}nav.toc li{margin:.1em 0}nav.toc a{color:#1f5fa8;text-decoration:none}
td.top{font-weight:600}tr.group td{background:#fafbfc;text-align:left;font-weight:600}
"""


PM = "&nbsp;&plusmn;&nbsp;"
"""Between a mean and its standard error: non-breaking, so a `mean ± se` cell never wraps."""


def _fmt(v, nd=2):
    if v is None:
        return "&ndash;"
    return f"{v:.{nd}f}"


def _mse(c: dict, key: str, nd=2) -> str:
    """Mean &plusmn; standard error of a cell's metric."""
    se = c[key + "__se"]
    return _fmt(c[key], nd) + ("" if se is None else f"{PM}{se:.{nd}f}")


def _ci(lo_hi, pct=True) -> str:
    if lo_hi is None:
        return "&ndash;"
    lo, hi = lo_hi
    return f"[{lo:.0%},&nbsp;{hi:.0%}]" if pct else f"[{lo:.2f},&nbsp;{hi:.2f}]"


def _table(head: str, rows: list[str]) -> str:
    """A table in a box that scrolls sideways where the table is wider than the page (its cells never wrap)."""
    return f"<div class='scroll'><table>{head}{''.join(rows)}</table></div>"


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
    se = "" if e["stderr"] is None else f"{PM}{e['stderr']:.{nd}f}"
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
    return _table(head, rows)


def _table_ii_html(t: dict) -> str:
    head = "<tr><th class='l'>Sensor</th><th>n</th><th>capture</th>" + "".join(
        f"<th>{COLUMN_TITLES[c]}</th><th>paper</th><th>diff</th>" for c in TABLE_COLUMNS
    ) + "</tr>"
    rows = []
    for label, row in t.items():
        cells = "".join(_cell(row[c]) for c in TABLE_COLUMNS)
        rows.append(f"<tr><td class='l'>{_esc(label)}</td><td>{_esc(row['n_trials'])}</td><td>{row['capture_rate']:.0%}</td>{cells}</tr>")
    return _table(head, rows)


def _label_cell(c: dict, show_arch: bool) -> str:
    arch = f"<td class='l'>{_esc(c['arch'])}</td>" if show_arch else ""
    return f"<td class='l'>{_esc(c['label'])}</td>{arch}"


OUTCOME_WORDS = (("n_docked", "docked"), ("n_keepout", "keep-out"), ("n_hard_contact", "hard contact"), ("n_timeout", "timeout"),
                 ("n_diverged", "diverged"))


def _outcome_cells(c: dict) -> str:
    """Trials, capture rate with its interval, and the count of every outcome that occurred, in three cells."""
    cls = "ok" if c["capture_rate"] == 1 else "bad"
    counts = " &middot; ".join(f"{word}&nbsp;{c[k]:,}" for k, word in OUTCOME_WORDS if c[k])
    return (f"<td>{c['n_trials']:,}</td><td><span class='{cls}'>{c['capture_rate']:.0%}</span> {_ci(c['capture_rate_ci95'])}</td>"
            f"<td class='l'>{counts}</td>")


OUTCOME_HEAD = "<th>n</th><th>capture (95 % interval)</th><th class='l'>outcomes</th>"


def _headline_html(cells: list[dict], show_ic: bool, show_arch: bool) -> str:
    head = ("<tr>" + ("<th class='l'>x, y, z (cm)</th>" if show_ic else "") + "<th class='l'>label</th>"
            + ("<th class='l'>arch</th>" if show_arch else "") + OUTCOME_HEAD
            + "".join(f"<th>{_esc(METRIC_BY_KEY[k].title)}</th>" for k in HEADLINE) + "</tr>")
    rows = []
    for c in cells:
        ic = f"<td class='l'>{_esc(c['ic_label'])}</td>" if show_ic else ""
        rows.append(f"<tr>{ic}{_label_cell(c, show_arch)}{_outcome_cells(c)}" + "".join(f"<td>{_mse(c, k)}</td>" for k in HEADLINE) + "</tr>")
    return _table(head, rows)


RANK_TITLES = {"fuel_l1_cm_s": "fuel, L1 (cm/s)", "time_s": "time (s)", "contact_speed_l2_cm_s": "contact speed, L2 (cm/s)"}


def _summary_html(ranking: list[dict], anchors: dict[tuple, str]) -> str:
    """Every comparison's labels in rank order (capture rate, then fuel) in one table: each metric's mean with its
    95 % interval and the label's rank in that column; each group's row links to its section."""
    head = ("<tr><th>rank</th><th class='l'>label</th><th>n</th><th>capture</th><th>95 % interval</th>"
            + "".join(f"<th>{t}: mean</th><th>95 % interval</th>" for t in RANK_TITLES.values()) + "</tr>")
    rows = []
    width = 5 + 2 * len(RANK_TITLES)
    for rank in ranking:
        key = (rank["profile"], rank["approach"], rank["sensor"], rank["filter"])
        name = f"{_esc(rank['profile'])}, {_esc(rank['approach'])}, {_esc(row_label(rank['sensor'], rank['filter']))}"
        link = f"<a href='#{anchors[key]}'>{name}</a>" if key in anchors else name
        rows.append(f"<tr class='group'><td colspan={width}>{link}</td></tr>")
        for r in rank["rows"]:
            top = " class='top'" if r["rank"] == 1 and len(rank["rows"]) > 1 else ""
            cap = (f"<td>{r['capture_rate']:.0%} <span class='meta'>#{r['capture_rate__rank']}</span></td>"
                   f"<td>{_ci(r['capture_rate_ci95'])}</td>")
            vals = "".join(f"<td>{_fmt(r[k])} <span class='meta'>#{r[k + '__rank']}</span></td><td>{_ci(r[k + '__ci95'], pct=False)}</td>"
                           for k in RANK_TITLES)
            rows.append(f"<tr><td{top}>{r['rank']}</td><td class='l'{top}>{_esc(r['label'])}</td><td>{r['n_trials']}</td>{cap}{vals}</tr>")
    return _table(head, rows)


CLEAR_INDEX = 0.05
"""A sensitivity index is named (bold, and in the summary) where it less its bootstrap half-width exceeds this."""


def _sensitivity_html(cells: list[dict], inputs: list[str], outcomes: dict[str, str]) -> str:
    """One row per label and drawn input: its first-order index for each outcome metric, with the bootstrap half-width;
    each label's largest index per metric in bold where it clearly exceeds zero."""
    head = ("<tr><th class='l'>label</th><th class='l'>drawn input</th>"
            + "".join(f"<th>{_esc(t)}</th>" for t in outcomes.values()) + "</tr>")
    rows = []
    for c in cells:
        best = {}
        for k, m in c["metrics"].items():
            if m.get("S1"):
                best[k] = max(m["S1"], key=lambda name: -1.0 if m["S1"][name] is None else m["S1"][name])
        for name in inputs:
            tds = []
            for k in outcomes:
                m = c["metrics"].get(k, {})
                v = (m.get("S1") or {}).get(name)
                if "note" in m:
                    tds.append(f"<td class='meta' title='{_esc(m['note'])}'>&ndash;</td>")
                elif v is None:
                    tds.append("<td>&ndash;</td>")
                else:
                    conf = m["S1_conf"].get(name)
                    text = f"{max(v, 0.0):.2f}" + ("" if conf is None else f"{PM}{conf:.2f}")
                    clear = v - (conf or 0.0) > CLEAR_INDEX
                    tds.append(f"<td{' class=top' if best.get(k) == name and clear else ''}>{text}</td>")
            rows.append(f"<tr><td class='l'>{_esc(c['label'])}</td><td class='l'><code>{_esc(name)}</code></td>{''.join(tds)}</tr>")
    return _table(head, rows)


def _strongest_inputs(cells: list[dict], outcomes: dict[str, str]) -> list[str]:
    """Per label, each metric's most influential drawn input where its index clearly exceeds zero (`CLEAR_INDEX`)."""
    out = []
    for c in cells:
        said = []
        for k, title in outcomes.items():
            m = c["metrics"].get(k, {})
            ranked = sorted(((v, name) for name, v in (m.get("S1") or {}).items() if v is not None), reverse=True)
            if ranked and ranked[0][0] - (m["S1_conf"].get(ranked[0][1]) or 0.0) > CLEAR_INDEX:
                said.append(f"{_esc(title)}: <code>{_esc(ranked[0][1])}</code> (S1 {ranked[0][0]:.2f})")
        if said:
            out.append(f"<li>{_esc(c['label'])} ({_esc(row_label(c['sensor'], c['filter']))}): {'; '.join(said)}</li>")
    return out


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
    return _table(head, rows)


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
    return _table(head, rows)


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
    return _table(head, rows)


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


CAPTURE_FIGURE_MAX_ICS = 6
"""With more initial conditions than this, the capture-rate figure pools them per label."""


def comparison_figures(con, group_cells: list[dict], dispersed: bool, fronts: list[dict],
                       effects: list[dict], swept: list[dict] = ()) -> list[tuple[str, bytes]]:
    """Capture rates, distributions, the fuel-time fronts of cell means (`fronts`: `pareto_fronts`'s entries of this
    group), and for drawn inputs the dispersion map and capture and fuel per bin of each input (`effects`:
    `dispersion.parameter_effects`'s entries of this group) of one (profile, approach, sensor, filter); with a
    `[sweep]`, the metrics against each swept value first (`swept`: `sweep.sweep_effects`'s entries of this group)."""
    c0 = group_cells[0]
    where = f"{c0['profile']}, {c0['approach']}, {_sensor(c0)}"
    n_ics = len({c["ic_group"] for c in group_cells})
    pooled = "" if n_ics == 1 else f", pooled over {n_ics} initial conditions"
    labels = list(dict.fromkeys(c["label"] for c in group_cells))
    samples = _group_samples(con, c0["profile"], c0["approach"], c0["sensor"], c0["filter"])
    samples = {lab: samples[lab] for lab in labels if lab in samples}
    out = []
    png = figures.sweep_figure(list(swept), f"against the swept values, {where}{pooled}")
    if png is not None:
        out.append((f"Capture rate and means against each swept value ({where}{pooled}; 95 % intervals)", png))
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
    points = [p | {"ic_label": f["ic_label"]} for f in fronts for p in f["points"]]
    per_ic = "each initial condition's" if n_ics > 1 else "the"
    png = figures.cell_means_pareto(points, f"mean fuel against mean time per cell, {where}")
    if png is not None:
        out.append((f"Mean fuel against mean time per label with {per_ic} Pareto front ({where})", png))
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
    if effects:
        png = figures.binned_effects(effects, "capture_rate", f"capture rate per bin of each drawn input (Wilson 95 % intervals), {where}")
        if png is not None:
            out.append((f"Capture rate against each drawn input ({where})", png))
        png = figures.binned_effects(effects, "fuel_l1_cm_s", f"mean fuel per bin of each drawn input (95 % intervals), {where}")
        if png is not None:
            out.append((f"Fuel against each drawn input ({where})", png))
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


@dataclass
class _Study:
    """What the report shows of one study folder, computed once: report.json's content and the page's parts."""

    root: Path
    manifest: dict
    dispersed: bool
    cells: list[dict]
    ranking: list[dict]
    tables: dict
    n_rows: int
    parameters: dict[str, dict[str, float]]
    outcome_totals: dict[str, int]
    fronts: list[dict]
    inputs: list
    effects: list[dict]
    swept: list[dict]
    groups: dict[tuple, list[dict]]
    """(profile, approach, sensor, filter) -> its cells, in order."""
    paper_figs: dict[str, list[tuple[str, figures.PNG]]]
    comp_figs: dict[tuple, list[tuple[str, figures.PNG]]]
    nav_errors: list[dict]
    nav_figs: dict[str, list[tuple]]
    """profile -> ((profile, approach), title, png, rows) per approach with a figure."""
    paired: dict
    sens: dict
    camera_fig: Path | None
    starts: list[dict]
    """`starts.start_stats`: per label and start group ([] without `[[starts]]`)."""
    start_figs: list[tuple[str, figures.PNG]]
    """The approach figure of each (profile, sensor, filter) of a study with start groups."""

    @property
    def st(self) -> dict:
        return self.manifest["study"]

    @property
    def complete(self) -> bool:
        return self.n_rows == self.manifest["n_trials"]

    @property
    def profiles(self) -> list[str]:
        return list(dict.fromkeys(c["profile"] for c in self.cells))

    @property
    def group_anchor(self) -> dict[tuple, str]:
        return {g: "cmp-" + "-".join(_slug(k) for k in g) for g in self.groups}

    def pairs_of(self, g: tuple) -> list[dict]:
        """The paired differences of comparison `g`."""
        return _of_group(self.paired["pairs"], g)


def _of_group(entries: list[dict], g: tuple) -> list[dict]:
    """The entries of comparison `g` (profile, approach, sensor, filter)."""
    return [e for e in entries if (e["profile"], e["approach"], e["sensor"], e["filter"]) == g]


def _build_report(root: Path) -> tuple[Path, Path]:
    s = _analyse(root, store.read_manifest(root))
    js_path = root / "report.json"
    store.write_json_atomic(js_path, _report_json(s))
    html_path = root / "report.html"
    text = _report_html(s)
    write_atomic(html_path, lambda tmp: Path(tmp).write_text(text))
    return html_path, js_path


def _analyse(root: Path, manifest: dict) -> _Study:
    """The study's tables and statistics, with its figures sent to the pool first so that they draw meanwhile."""
    st = manifest["study"]
    dispersed = is_dispersed(st)
    con = store.connect(root)
    cells = cell_stats(con, st)
    ranking = rankings(con, st)
    tables = paper_tables(cells, st)
    n_rows = con.execute("SELECT count(*) FROM trials").fetchone()[0]
    parameters = dispersed_parameters(con)
    outcome_totals = dict(con.execute("SELECT outcome_name, count(*) FROM trials GROUP BY ALL ORDER BY ALL").fetchall())
    fronts = pareto_fronts(cells)
    inputs = dispersion.drawn_inputs(con, st)
    effects, swept = dispersion.parameter_effects(con, st, inputs), sweep.sweep_effects(cells)
    paper_figs = _paper_figures(con, cells, st)
    groups: dict[tuple, list[dict]] = {}
    for c in cells:
        groups.setdefault(group_key(c)[:4], []).append(c)
    comp_figs = {g: comparison_figures(con, gc, dispersed, *(_of_group(x, g) for x in (fronts, effects, swept)))
                 for g, gc in groups.items()}
    nav_errors, nav_figs = _navigation(con, cells)
    start_rows = starts.start_stats(con, st)
    start_figs = _start_figures(con, manifest, start_rows)
    # after the figures: computed while the pool draws them
    paired = paired_differences(con, st)
    sens = dispersion.sensitivity(con, st, inputs)
    camera_fig = None
    if any("camera" in c["sensor"] for c in cells):
        camera_fig = _camera_characterisation(root, next(c["profile"] for c in cells if "camera" in c["sensor"]))
    return _Study(root=root, manifest=manifest, dispersed=dispersed, cells=cells, ranking=ranking, tables=tables,
                  n_rows=n_rows, parameters=parameters, outcome_totals=outcome_totals, fronts=fronts, inputs=inputs,
                  effects=effects, swept=swept, groups=groups, paper_figs=paper_figs, comp_figs=comp_figs,
                  nav_errors=nav_errors, nav_figs=nav_figs, paired=paired, sens=sens, camera_fig=camera_fig,
                  starts=start_rows, start_figs=start_figs)


def _start_figures(con, manifest: dict, start_rows: list[dict]) -> list[tuple[str, figures.PNG]]:
    """The approach figure of each (profile, sensor, filter) of the start groups' rows: each group's first stored
    trial per label, its hold point and box, the corridor and the keep-out sphere the profile ran with."""
    from proxops.profiles import APPROACH_PORTS_M

    groups = {g["name"]: g for g in manifest["study"].get("starts") or []}
    out = []
    for profile, sensor, filt in dict.fromkeys((r["profile"], r["sensor"], r["filter"]) for r in start_rows):
        drawn = []
        for name in dict.fromkeys(r["start"] for r in start_rows if (r["profile"], r["sensor"], r["filter"]) == (profile, sensor, filt)):
            g = groups.get(name)
            if g is None:
                continue
            approach = g.get("approach") or manifest["study"].get("approach", "rbar")
            width = g.get("half_width_cm") or g.get("sigma_cm")
            drawn.append({"name": name, "approach": approach, "hold_point_m": np.asarray(g["center_cm"]) / 100.0,
                          "half_width_m": None if width is None else np.asarray(width) / 100.0,
                          "port_m": APPROACH_PORTS_M[approach],
                          "paths": starts.start_trajectories(con, profile, sensor, filt, name)})
        where = f"{profile}, {row_label(sensor, filt)}"
        png = figures.approach_figure(drawn, starts.safety_geometry(manifest, profile),
                                      f"the approach from each start group, first stored trial per label ({where})")
        if png is not None:
            out.append((f"The approach from each start group: LVLH planes, hold points, corridor, keep-out sphere ({where})", png))
    return out


def _paper_figures(con, cells: list[dict], st: dict) -> dict[str, list[tuple[str, figures.PNG]]]:
    """The paper's figures per profile with paper cells: of the trial from (254, 127, 94) cm, else of the first
    initial condition with stored trajectories."""
    stored_ics = [tuple(float(v) for v in ic) for ic in (st.get("trajectory_ics_cm") or [])]
    fig_ic = FIGURE_IC_CM if FIGURE_IC_CM in stored_ics or not stored_ics else stored_ics[0]
    paper_figs = {}
    for profile in sorted({c["profile"] for c in paper_cells(cells, st)}):
        trajs = figures.load_sample_trajectories(con, profile, fig_ic)
        paper_figs[profile] = figures.paper_figures(trajs, ic_label(*fig_ic))
    return paper_figs


def _navigation(con, cells: list[dict]) -> tuple[list[dict], dict[str, list[tuple]]]:
    """The navigation error rows of every (profile, approach), and per profile its figures (`_Study.nav_figs`)."""
    nav_errors, nav_figs = [], {}
    for profile, approach in sorted({(c["profile"], c["approach"]) for c in cells}):
        rows = figures.navigation_errors(con, VIEW, profile, approach)
        nav_errors += [{"profile": profile, "approach": approach} | r for r in rows]
        png = figures.navigation_error_figure(rows, f"navigation error of the recorded trials, {profile}, {approach}")
        if png is not None:
            nav_figs.setdefault(profile, []).append(
                ((profile, approach), f"Navigation error per sensor and filter ({profile}, {approach})", png, rows))
    return nav_errors, nav_figs


def _report_json(s: _Study) -> dict:
    """report.json's content."""
    figure_titles = {p: [t for t, _ in s.paper_figs.get(p, [])] + [t for g, f in s.comp_figs.items() if g[0] == p for t, _ in f]
                     + [t for _, t, _, _ in s.nav_figs.get(p, [])] for p in s.profiles}
    if s.start_figs:
        figure_titles["starts"] = [t for t, _ in s.start_figs]
    return {
        "study": s.st["name"],
        "digest": s.manifest["digest"],
        "complete": s.complete,
        "n_trials": s.n_rows,
        "n_trials_planned": s.manifest["n_trials"],
        "outcomes": s.outcome_totals,
        "dispersed": s.dispersed,
        "parameters": s.parameters,
        "tables": s.tables,
        "cells": s.cells,
        "paired": s.paired["pairs"],
        "ranking": s.ranking,
        "pareto": s.fronts,
        "navigation_error": s.nav_errors,
        "parameter_effects": s.effects,
        "sweep": s.swept,
        "sensitivity": s.sens,
        "paired_note": s.paired["note"],
        "environment": s.manifest["environment"],
        "figures": figure_titles,
        "camera_characterisation": None if s.camera_fig is None else str(s.camera_fig.relative_to(s.root)),
        "starts": s.starts,
        "generated_unix_s": time.time(),
    }


class _Toc:
    """The page's sections as their headings are written: (level, anchor, title), in page order."""

    def __init__(self):
        self.entries: list[tuple[int, str, str]] = []

    def heading(self, level: int, title: str, anchor: str) -> str:
        """The heading's HTML, recorded in the table of contents (a repeated anchor gets a number)."""
        anchor = f"{anchor}-{len(self.entries)}" if any(a == anchor for _, a, _ in self.entries) else anchor
        self.entries.append((level, anchor, title))
        return f"<h{level} id='{anchor}'>{title}</h{level}>"


def _report_html(s: _Study) -> str:
    """report.html's text: the study's heading and table of contents, the summary, each profile's section, and
    the sections over the whole study."""
    toc = _Toc()
    body = _summary_section(s, toc) + _starts_section(s, toc)
    for profile in s.profiles:
        body += _profile_section(s, toc, profile)
    body += _study_sections(s, toc)
    return "\n".join(_page_head(s, toc) + body + ["</body></html>"])


def _page_head(s: _Study, toc: _Toc) -> list[str]:
    """The page's head, title, what the study ran and the table of contents."""
    st, manifest, cells, env = s.st, s.manifest, s.cells, s.manifest["environment"]
    approaches = ", ".join(dict.fromkeys(c["approach"] for c in cells))
    ic_desc = (f"initial states drawn about {len(st['starts'])} hold points ({_esc(', '.join(g['name'] for g in st['starts']))})"
               if st.get("starts") else f"initial states drawn by the {_esc(st['ics']['sampler'])} sampler" if s.dispersed
               else f"{len({c['ic_group'] for c in cells})} grid initial condition(s)")
    return [
        f"<!doctype html><html><head><meta charset='utf-8'><title>proxops report: {_esc(st['name'])}</title><style>{CSS}</style></head><body>",
        f"<h1>proxops study <em>{_esc(st['name'])}</em></h1>",
        f"<p class='meta'>{s.n_rows:,} of {_esc(_count(manifest['n_trials']))} trials{'' if s.complete else ' (incomplete: resume the study to finish)'}; "
        f"profiles {_esc(', '.join(s.profiles))}; labels {_esc(', '.join(dict.fromkeys(c['label'] for c in cells)))}; "
        f"approach {_esc(approaches)}; {ic_desc}; seed {_esc(st.get('seed'))}; digest {_esc(manifest['digest'])}.<br>"
        f"proxops {_esc(env['proxops'])}, numpy {_esc(env['numpy'])} ({_esc(env['blas'])}), {_esc(env['cpu'])}.</p>",
        ("" if not s.parameters else "<p class='meta'>Dispersed parameters (range over the trials): " + ", ".join(
            f"<code>{_esc(k)}</code> {v['min']:.4g} to {v['max']:.4g}" for k, v in s.parameters.items()) + ".</p>"),
        "<p>Outcomes: " + ", ".join(f"{_esc(k)} {v:,}" for k, v in s.outcome_totals.items()) + ". Means are over captured (docked) trials "
        "(closest approach: over all trials), &plusmn; one standard error; capture-rate intervals are Wilson 95 % score intervals. "
        "Paired differences compare two labels on the same initial state and noise draws.</p>",
        _toc_html(toc.entries),
    ]


def _summary_section(s: _Study, toc: _Toc) -> list[str]:
    """Every comparison's labels in rank order, and the drawn input each metric depends on most."""
    body = [toc.heading(2, "Summary", "summary"),
            "<p>Every comparison's labels in rank order: by capture rate (higher first), then by fuel. Means are over "
            "docked trials, pooled over the comparison's initial conditions, with 95 % intervals (capture rate: Wilson; "
            "means: &plusmn; 1.96 standard errors); #n is the label's rank in that column (1 = best).</p>",
            _summary_html(s.ranking, s.group_anchor)]
    strongest = _strongest_inputs(s.sens["cells"], s.sens["outcomes"])
    if strongest:
        body.append("<p>The drawn input each metric depends on most (first-order sensitivity index S1, "
                    "<a href='#sensitivity'>below</a>):</p><ul>" + "".join(strongest) + "</ul>")
    return body


def _starts_section(s: _Study, toc: _Toc) -> list[str]:
    """Per label and start group: capture, delta-v, propellant, time, keep-out and corridor counts; the figures."""
    if not s.starts:
        return []
    head = ("<tr><th class='l'>start group</th><th class='l'>label</th><th class='l'>profile</th><th class='l'>sensor</th>"
            "<th>trials</th><th>captured</th><th>95 % interval</th><th>delta-v (m/s)</th><th>propellant (g)</th>"
            "<th>time (s)</th><th>longest (s)</th><th>keep-out entries</th><th>hard contacts</th><th>timeouts</th>"
            "<th>left the corridor</th><th>steps outside the cone</th><th>not passively safe</th>"
            "<th>time not passively safe (s)</th></tr>")
    rows = []
    def mse(r: dict, key: str, nd: int, scale: float = 1.0) -> str:
        v, se = r[key], r[key + "__se"]
        return "&ndash;" if v is None else f"{v * scale:.{nd}f}" + ("" if se is None else f"{PM}{se * scale:.{nd}f}")

    geo = {p: starts.safety_geometry(s.manifest, p) for p in s.profiles}
    for r in s.starts:
        bad = " class='bad'" if r["n_keepout"] else ""
        checked = geo[r["profile"]]["passive_safety_orbits"] > 0 and r["n_unsafe"] is not None
        unsafe = f"<td>{r['n_unsafe']}</td><td>{_fmt(r['unsafe_s'], 0)}</td>" if checked else "<td>&ndash;</td>" * 2
        rows.append(f"<tr><td class='l'>{_esc(r['start'])} ({_esc(r['approach'])})</td><td class='l'>{_esc(r['label'])}</td>"
                    f"<td class='l'>{_esc(r['profile'])}</td><td class='l'>{_esc(row_label(r['sensor'], r['filter']))}</td>"
                    f"<td>{r['n_trials']}</td><td>{r['capture_rate']:.0%} ({r['n_docked']})</td><td>{_ci(r['capture_rate_ci95'])}</td>"
                    f"<td>{mse(r, 'dv_l1_mps', 3)}</td><td>{mse(r, 'propellant_kg', 1, 1000.0)}</td>"
                    f"<td>{mse(r, 'time_s', 0)}</td><td>{_fmt(r['time_s__max'], 0)}</td>"
                    f"<td{bad}>{r['n_keepout']}</td><td>{r['n_hard_contact']}</td><td>{r['n_timeout']}</td>"
                    f"<td>{r['n_corridor']}</td><td>{_fmt(r['cone_steps'], 1)}</td>{unsafe}</tr>")
    corridor = "; ".join(f"{_esc(p)}: cone {_fmt(g['cone_deg'], 0)}&deg; about the docking axis within "
                         f"{_fmt(g['cone_range_m'], 1)} m of the port, keep-out sphere {_fmt((g['keepout_radius_m'] or 0) * 100, 2)} cm"
                         for p, g in geo.items())
    passive = "; ".join(f"{_esc(p)}: free drift over {_fmt(g['passive_safety_orbits'], 1)} orbits out of "
                        + (f"a {_fmt(g['passive_safety_radius_m'], 1)} m sphere" if g["passive_safety_radius_m"] > 0
                           else "the keep-out sphere")
                        + f", not checked within {_fmt(g['passive_safety_range_m'], 1)} m of the port"
                        for p, g in geo.items() if g["passive_safety_orbits"] > 0)
    body = [toc.heading(2, "Start groups", "starts"),
            "<p>Each start group's trials per label: capture rate (Wilson 95 % interval); over the docked trials the mean "
            "delta-v (sum of per-axis |dv|), propellant (rocket equation) and time, &plusmn; one standard error, and the "
            "longest time; over all trials the collisions inside the keep-out sphere, the hard contacts and the timeouts, "
            "the trials with a step inside the corridor's range but outside its cone, and the mean number of such steps "
            f"per trial ({corridor}); the trials with a step not passively safe (its free drift, no further burn, would "
            "enter the keep-out sphere, or a larger one) and the mean time per trial spent so"
            + (f" ({passive})" if passive else " (&ndash;: not checked; see the passive_safety_orbits parameter)") + ".</p>",
            _table(head, rows)]
    for title, png in s.start_figs:
        body.append(_img(title, png))
    return body


def _profile_section(s: _Study, toc: _Toc, profile: str) -> list[str]:
    """One profile: its note, the paper's tables and figures, each comparison, the navigation error."""
    body = [toc.heading(2, f"Profile <code>{_esc(profile)}</code>", f"profile-{_slug(profile)}")]
    if profile in PROFILE_NOTES:
        body.append(f"<p>{PROFILE_NOTES[profile]}</p>")
    body += _paper_tables_section(toc, profile, s.tables.get(profile))
    if s.paper_figs.get(profile):
        body.append(toc.heading(3, "The paper's figures", f"paper-figures-{profile}"))
    for title, png in s.paper_figs.get(profile, []):
        body.append(_img(title, png))
    for g, gc in s.groups.items():
        if g[0] == profile:
            body += _comparison_section(s, toc, g, gc)
    for (_, approach), title, png, rows in s.nav_figs.get(profile, []):
        body.append(toc.heading(3, f"Navigation error, {_esc(approach)}", f"nav-{_slug(profile)}-{_slug(approach)}"))
        body.append(_img(title, png) + "<p>RMS distance between the navigation estimate and the truth over each recorded "
                    "trial's steps after the first fix; the point is the mean over the recorded trials (n) with its "
                    "95 % bootstrap interval (the exact sensor's error is zero).</p>" + _navigation_html(rows))
    return body


def _paper_tables_section(toc: _Toc, profile: str, tabs: dict | None) -> list[str]:
    """The paper's Tables I-III of one profile, those it has."""
    if not tabs:
        return []
    body = ["<p><span class='paper'>Grey</span> columns are the paper's published values, which it truncates "
            "rather than rounds (2.53 stands for [2.53, 2.54)).</p>"]
    if tabs["table_I"]:
        body.append(toc.heading(3, "Table I: exact sensor, noisy thrusters", f"table-i-{profile}") + _table_i_html(tabs["table_I"]))
    ic = ic_label(*TABLES_IC_CM)
    if tabs["table_II"]:
        body.append(toc.heading(3, f"Table II: deliberative, all sensors, IC {ic} cm", f"table-ii-{profile}")
                    + _table_ii_html(tabs["table_II"]))
    if tabs["table_III"]:
        body.append(toc.heading(3, f"Table III: reactive, all sensors, IC {ic} cm", f"table-iii-{profile}")
                    + _table_ii_html(tabs["table_III"]))
    return body


def _comparison_section(s: _Study, toc: _Toc, g: tuple, gc: list[dict]) -> list[str]:
    """One comparison (profile, approach, sensor, filter): headline and distribution tables, paired differences,
    its figures and its sensitivity indices."""
    show_ic = not s.dispersed and len({c["ic_group"] for c in gc}) > 1
    show_arch = any(c["label"] != c["arch"] for c in gc)
    ic_text = "dispersed initial states" if s.dispersed else (f"IC {gc[0]['ic_label']} cm" if not show_ic else "per initial condition")
    body = [toc.heading(3, f"Comparison: {_esc(g[1])} approach, sensor {_esc(_sensor(gc[0]))}, {ic_text}", s.group_anchor[g]),
            _headline_html(gc, show_ic, show_arch),
            "<details><summary>distributions of every metric (sd, percentiles, max)</summary>"
            + _distribution_html(gc, show_ic) + "</details>"]
    pairs = s.pairs_of(g)
    if pairs:
        body.append("<h4>Paired differences on common trials (bootstrap 95 % intervals)</h4>" + _paired_html(pairs, show_ic))
    for title, png in s.comp_figs[g]:
        body.append(_img(title, png))
    sens_cells = _of_group(s.sens["cells"], g)
    if sens_cells:
        body.append("<h4>Sensitivity of each metric to the drawn inputs (RBD-FAST first-order indices)</h4>"
                    + _sensitivity_html(sens_cells, [d.name for d in s.inputs], s.sens["outcomes"]))
    return body


def _study_sections(s: _Study, toc: _Toc) -> list[str]:
    """The sections over the whole study: sensitivity, the camera's error sweep, every cell."""
    body = []
    if s.sens["cells"]:
        body.append(toc.heading(2, "Sensitivity to the drawn inputs", "sensitivity")
                    + f"<p>{_esc(s.sens['method'])}: the share of each metric's variance over the trials that one drawn input "
                    "explains alone (0: none, 1: all), estimated from the trials as run (Tarantola et al. 2006, with "
                    "Tissot and Prieur's bias correction), &plusmn; the half-width of a 95 % bootstrap interval; each label's "
                    "largest index in bold where, less that half-width, it exceeds 0.05. Metrics over docked trials are "
                    "analysed on the docked trials; a dash: too few trials, or a metric that does not vary (hover for why). "
                    "For independent inputs the indices add up to at most 1; the rest is interaction and noise. Per "
                    "comparison in its section above, and in report.json under "
                    "<code>sensitivity</code>.</p>")
    if s.paired["note"]:
        body.append(f"<p class='meta'>No paired differences: {_esc(s.paired['note'])}.</p>")
    if s.camera_fig is not None:
        b64 = base64.b64encode(s.camera_fig.read_bytes()).decode()
        body.append(toc.heading(2, "Camera sensor: estimate error against range (Fig. 7)", "camera")
                    + "<p>Rendered sweep over range and off-axis angle (<code>proxops camera-errors</code>): RMS error of "
                    "each pipeline (sub-pixel centroids with the size + offset estimate and with solvePnP, the "
                    "authors' circles) with the camera's image formation (noise, blur, background) off and on.</p>"
                    f"<img alt='camera error against range' src='data:image/png;base64,{b64}'>")
    body.append(toc.heading(2, "Every cell: capture rate, outcomes and means", "cells")
                + "<details><summary>show all cells</summary>" + _cells_html(s.cells) + "</details>")
    return body


def _slug(text: str) -> str:
    """An HTML id made of `text`'s letters and digits."""
    return re.sub(r"[^a-z0-9]+", "-", str(text).lower()).strip("-") or "x"


def _toc_html(toc: list[tuple[int, str, str]]) -> str:
    """The table of contents: the page's h2 sections, each with its h3 sections nested."""
    items, open_sub = [], False
    for level, anchor, title in toc:
        link = f"<a href='#{anchor}'>{title}</a>"
        if level == 2:
            if open_sub:
                items.append("</ul></li>")
                open_sub = False
            elif items:
                items.append("</li>")
            items.append(f"<li>{link}")
        else:
            if not open_sub:
                items.append("<ul>")
                open_sub = True
            items.append(f"<li>{link}</li>")
    items.append("</ul></li>" if open_sub else "</li>")
    return "<nav class='toc'><strong>Contents</strong><ul>" + "".join(items) + "</ul></nav>"


def _navigation_html(rows: list[dict]) -> str:
    head = ("<tr><th class='l'>label</th><th class='l'>sensor</th><th>recorded trials</th><th>steps</th>"
            "<th>RMS error (cm): mean</th><th>95 % interval</th><th>least trial</th><th>largest trial</th></tr>")
    out = []
    for r in rows:
        ci = r["rms_m__ci95"]
        out.append(f"<tr><td class='l'>{_esc(r['label'])}</td><td class='l'>{_esc(row_label(r['sensor'], r['filter']))}</td>"
                   f"<td>{r['n_trials']}</td><td>{r['n_steps']:,}</td><td>{r['rms_m'] * 100:.3f}</td>"
                   f"<td>{'&ndash;' if ci is None else f'[{ci[0] * 100:.3f},&nbsp;{ci[1] * 100:.3f}]'}</td>"
                   f"<td>{r['rms_m__min'] * 100:.3f}</td><td>{r['rms_m__max'] * 100:.3f}</td></tr>")
    return _table(head, out)


def load_report(root: Path) -> dict:
    return json.loads((Path(root) / "report.json").read_text())
