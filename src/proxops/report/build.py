"""Write a study folder's report.html (self-contained, figures embedded) and report.json."""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

from proxops.io import write_atomic
from proxops.paper_data import TABLE_COLUMNS, TABLES_IC_CM
from proxops.report import figures
from proxops.report.tables import cell_stats, ic_label, paper_tables
from proxops.study import store

COLUMN_TITLES = {
    "time_s": "Time (s)",
    "fuel_l1_cm_s": "Fuel (cm/s)",
    "miss_yz_l1_cm": "Distance (cm)",
    "contact_speed_l1_cm_s": "Rate (cm/s)",
}

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.6em}h2{font-size:1.25em;margin-top:2em;border-bottom:1px solid #ddd}h3{font-size:1.05em}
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


def _cell(e, nd=2):
    """Our value with standard error, the paper's value, and the difference."""
    if e is None:
        return "<td></td><td></td><td></td>"
    se = "" if e["stderr"] is None else f" &plusmn; {e['stderr']:.{nd}f}"
    return f"<td>{_fmt(e['value'], nd)}{se}</td><td class='paper'>{_fmt(e['paper'], nd)}</td><td>{_fmt(e['diff'], nd)}</td>"


def _table_i_html(t1: dict) -> str:
    head = (
        "<tr><th class='l' rowspan=2>x, y, z (cm)</th><th colspan=6>Deliberative</th><th colspan=6>Reactive</th></tr><tr>"
        + "<th>Time (s)</th><th>paper</th><th>diff</th><th>Fuel (cm/s)</th><th>paper</th><th>diff</th>" * 2
        + "</tr>"
    )
    rows = []
    for ic, row in t1.items():
        cells = "".join(_cell(row.get(f"{a}_{c}")) for a in ("deliberative", "reactive") for c in ("time_s", "fuel_l1_cm_s"))
        rows.append(f"<tr><td class='l'>{ic}</td>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _table_ii_html(t: dict) -> str:
    head = "<tr><th class='l'>Sensor</th><th>n</th><th>capture</th>" + "".join(
        f"<th>{COLUMN_TITLES[c]}</th><th>paper</th><th>diff</th>" for c in TABLE_COLUMNS
    ) + "</tr>"
    rows = []
    for label, row in t.items():
        cells = "".join(_cell(row[c]) for c in TABLE_COLUMNS)
        rows.append(f"<tr><td class='l'>{label}</td><td>{row['n_trials']}</td><td>{row['capture_rate']:.0%}</td>{cells}</tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def _cells_html(cells: list[dict]) -> str:
    head = (
        "<tr><th class='l'>profile</th><th class='l'>arch</th><th class='l'>sensor</th><th class='l'>approach</th><th>x, y, z (cm)</th>"
        "<th>n</th><th>capture</th><th>docked</th><th>collision</th><th>timeout</th><th>diverged</th>"
        "<th>time (s)</th><th>fuel L1 (cm/s)</th><th>fuel L2 (cm/s)</th><th>miss L2 (cm)</th><th>contact L2 (cm/s)</th><th>burns</th><th>dropouts</th></tr>"
    )
    rows = []
    for c in cells:
        sens = c["sensor"] + ("" if c["filter"] == "none" else "+" + c["filter"])
        cls = "ok" if c["capture_rate"] == 1 else "bad"

        def mse(k, c=c):
            v, se = c[k], c[k + "__se"]
            return _fmt(v) + ("" if se is None else f" &plusmn; {se:.2f}")

        rows.append(
            f"<tr><td class='l'>{c['profile']}</td><td class='l'>{c['arch']}</td><td class='l'>{sens}</td><td class='l'>{c['approach']}</td>"
            f"<td>{ic_label(c['x0_cm'], c['y0_cm'], c['z0_cm'])}</td><td>{c['n_trials']}</td><td class='{cls}'>{c['capture_rate']:.0%}</td>"
            f"<td>{c['n_docked']}</td><td>{c['n_collision']}</td><td>{c['n_timeout']}</td><td>{c['n_diverged']}</td>"
            f"<td>{mse('time_s')}</td><td>{mse('fuel_l1_cm_s')}</td><td>{mse('fuel_l2_cm_s')}</td><td>{mse('miss_l2_cm')}</td>"
            f"<td>{mse('contact_speed_l2_cm_s')}</td><td>{c['n_burns']:.0f}</td><td>{c['n_dropouts']:.0f}</td></tr>"
        )
    return f"<table>{head}{''.join(rows)}</table>"


FIGURE_IC_CM = (254.0, 127.0, 94.0)
"""The initial condition of the paper's Figs. 9-12."""


def _camera_characterisation(root: Path) -> Path | None:
    """The camera's error sweep (Fig. 7) into ``root/camera/``; None where no EGL context can be made."""
    try:
        from proxops.truth.camera.figures import camera_errors

        return Path(camera_errors(root / "camera")["png"])
    except RuntimeError:  # no EGL/GL on this machine: the report goes without the figure
        return None


def build_report(root: Path) -> tuple[Path, Path]:
    """Write ``root/report.html`` and ``root/report.json``; returns their paths."""
    root = Path(root)
    manifest = store.read_manifest(root)
    con = store.connect(root)
    cells = cell_stats(con)
    tables = paper_tables(cells)
    n_rows = con.execute("SELECT count(*) FROM trials").fetchone()[0]
    outcome_totals = dict(con.execute("SELECT outcome_name, count(*) FROM trials GROUP BY ALL ORDER BY ALL").fetchall())
    complete = n_rows == manifest["n_trials"]

    # the paper's figures use the trial from (254, 127, 94) cm; else the first IC with stored trajectories
    stored_ics = [tuple(float(v) for v in ic) for ic in manifest["study"].get("trajectory_ics_cm", [])]
    fig_ic = FIGURE_IC_CM if FIGURE_IC_CM in stored_ics or not stored_ics else stored_ics[0]
    figs = {}
    for profile in sorted({c["profile"] for c in cells}):
        trajs = figures.load_sample_trajectories(con, profile, fig_ic)
        figs[profile] = figures.paper_figures(trajs, ic_label(*fig_ic))
    camera_fig = None
    if any(c["sensor"].startswith("camera") for c in cells):
        camera_fig = _camera_characterisation(root)

    report = {
        "study": manifest["study"]["name"],
        "digest": manifest["digest"],
        "complete": complete,
        "n_trials": n_rows,
        "n_trials_planned": manifest["n_trials"],
        "outcomes": outcome_totals,
        "tables": tables,
        "cells": cells,
        "environment": manifest["environment"],
        "figures": {p: [t for t, _ in f] for p, f in figs.items()},
        "camera_characterisation": None if camera_fig is None else str(camera_fig.relative_to(root)),
        "generated_unix_s": time.time(),
    }
    js_path = root / "report.json"
    store.write_json_atomic(js_path, report)

    st = manifest["study"]
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>proxops report: {html.escape(st['name'])}</title><style>{CSS}</style></head><body>",
        f"<h1>proxops study <em>{html.escape(st['name'])}</em></h1>",
        f"<p class='meta'>{n_rows:,} of {manifest['n_trials']:,} trials{'' if complete else ' (incomplete: resume the study to finish)'}; "
        f"profiles {', '.join(st['profiles'])}; seed {st['seed']}; approach {st['approach']}; digest {manifest['digest']}.<br>"
        f"proxops {manifest['environment']['proxops']}, numpy {manifest['environment']['numpy']} ({html.escape(manifest['environment']['blas'])}), "
        f"{html.escape(str(manifest['environment']['cpu']))}.</p>",
        "<p>Outcomes: " + ", ".join(f"{k} {v:,}" for k, v in outcome_totals.items()) + ". Means are over captured (docked) trials, "
        "&plusmn; one standard error; <span class='paper'>grey</span> columns are the paper's published values, which it truncates "
        "rather than rounds (2.53 stands for [2.53, 2.54)).</p>",
    ]
    for profile, tabs in tables.items():
        note = (
            "The <code>paper</code> profile reproduces the published numbers (SPEC.md)."
            if profile == "paper"
            else "The <code>physical</code> profile: full CW dynamics, controllers see only estimates, Euclidean capture "
            "within 1.0 cm at no more than 3.00 cm/s. It is not meant to match the paper; the difference is the finding."
        )
        parts.append(f"<h2>Profile <code>{profile}</code></h2><p>{note}</p>")
        if tabs["table_I"]:
            parts.append("<h3>Table I: exact sensor, noisy thrusters</h3>" + _table_i_html(tabs["table_I"]))
        ic = ic_label(*TABLES_IC_CM)
        if tabs["table_II"]:
            parts.append(f"<h3>Table II: deliberative, all sensors, IC {ic} cm</h3>" + _table_ii_html(tabs["table_II"]))
        if tabs["table_III"]:
            parts.append(f"<h3>Table III: reactive, all sensors, IC {ic} cm</h3>" + _table_ii_html(tabs["table_III"]))
        for title, png in figs.get(profile, []):
            b64 = base64.b64encode(png).decode()
            parts.append(f"<h3>{html.escape(title)}</h3><img alt='{html.escape(title)}' src='data:image/png;base64,{b64}'>")
    if camera_fig is not None:
        b64 = base64.b64encode(camera_fig.read_bytes()).decode()
        parts.append("<h2>Camera sensor: estimate error against range (Fig. 7)</h2>"
                     f"<p>Rendered sweep over range and off-axis angle (<code>proxops camera-errors</code>).</p>"
                     f"<img alt='camera error against range' src='data:image/png;base64,{b64}'>")
    parts.append("<h2>Every cell: capture rate and outcomes</h2><details><summary>show all cells</summary>" + _cells_html(cells) + "</details>")
    parts.append("</body></html>")
    html_path = root / "report.html"
    text = "\n".join(parts)
    write_atomic(html_path, lambda tmp: Path(tmp).write_text(text))
    return html_path, js_path


def load_report(root: Path) -> dict:
    return json.loads((Path(root) / "report.json").read_text())
