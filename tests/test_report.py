"""The study report on synthetic trial tables: intervals, distributions, outcome splits, paired
differences, which sections a study gets, and figure axes that do not magnify ripple."""

from __future__ import annotations

import json
import re

import duckdb
import matplotlib.pyplot as plt
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.stats import binomtest

from proxops.report import figures
from proxops.report.build import build_report
from proxops.report.stats import min_span_limits, pareto_front, wilson_interval
from proxops.report.tables import cell_stats, paired_differences, paper_tables
from proxops.study import store

OUTCOME_CODE = {"docked": 1, "collision": 2, "timeout": 3, "diverged": 4}


def trials_table(cells: list[dict], seed: int = 0) -> pa.Table:
    """Trial rows in the study runner's schema, one block per cell.

    Each cell gives profile, label (arch defaults to it), sensor, filter, approach, ic_index,
    r0_m (3,), n, and optionally outcome (names, (n,)), collision_reason ((n,)), fuel_l1_mps
    ((n,)), time_s ((n,)), draw_id ((n,)) and params {name: (n,)}.
    """
    rng = np.random.default_rng(seed)
    cols: dict[str, list] = {}

    def put(name, values):
        cols.setdefault(name, []).append(np.asarray(values))

    next_id = 0
    for c in cells:
        n = c["n"]
        outcome = np.asarray(c.get("outcome", ["docked"] * n))
        r0 = np.broadcast_to(np.asarray(c.get("r0_m", (2.54, 1.27, 0.94)), dtype=np.float64), (n, 3))
        put("trial_id", np.arange(next_id, next_id + n, dtype=np.int64))
        next_id += n
        put("draw_id", np.asarray(c.get("draw_id", np.arange(n)), dtype=np.int64))
        for k in ("profile", "label", "sensor", "filter", "approach"):
            put(k, np.full(n, c.get(k, {"profile": "paper", "sensor": "exact", "filter": "none", "approach": "rbar"}.get(k))))
        put("arch", np.full(n, c.get("arch", c["label"])))
        put("ic_index", np.full(n, c.get("ic_index", 0), np.int64) if np.ndim(c.get("ic_index", 0)) == 0 else c["ic_index"])
        put("rep", np.arange(n, dtype=np.int64))
        for j, a in enumerate("xyz"):
            put(f"{a}0_m", r0[:, j])
            put(f"v{a}0_mps", np.zeros(n))
        put("seed", np.full(n, 7, np.int64))
        put("outcome", np.array([OUTCOME_CODE[o] for o in outcome], np.int8))
        put("outcome_name", outcome)
        put("collision_reason", np.asarray(c.get("collision_reason", np.where(outcome == "collision", "keepout", ""))))
        put("time_s", np.asarray(c.get("time_s", rng.normal(580.0, 3.0, n))))
        fuel = np.asarray(c.get("fuel_l1_mps", rng.lognormal(np.log(0.03), 0.3, n)))
        put("fuel_l1_mps", fuel)
        put("fuel_l2_mps", fuel * 0.8)
        for k in ("miss_l2_m", "miss_yz_l1_m", "contact_speed_l2_mps", "contact_speed_l1_mps"):
            put(k, rng.uniform(0.0, 0.03, n))
        for k in ("n_burns", "n_dropouts", "n_steps", "n_cone_violations"):
            put(k, rng.integers(0, 50, n).astype(np.int64))
        put("closest_approach_m", np.asarray(c.get("closest_approach_m", rng.uniform(0.0, 0.5, n))))
        put("t_closest_s", rng.uniform(0, 600, n))
        put("max_speed_within_1m_mps", rng.uniform(0, 0.05, n))
        for a in ("x", "y", "z"):
            put(f"{a}f_m", rng.normal(0, 0.01, n))
            put(f"v{a}f_mps", rng.normal(0, 0.01, n))
        for name, values in c.get("params", {}).items():
            put(f"param__{name}", values)
    return pa.table({k: np.concatenate(v) for k, v in cols.items()})


def connect_table(table: pa.Table):
    con = duckdb.connect()
    con.register("trials", table)
    return con


def write_study(root, table: pa.Table, study: dict, trajectories: pa.Table | None = None):
    """A study folder (manifest and one verified chunk) holding `table`, as the runner leaves it."""
    (root / "trials").mkdir(parents=True)
    n = table.num_rows
    name = f"chunk-{0:09d}-{n - 1:09d}"
    rel = f"trials/{name}.parquet"
    pq.write_table(table, root / rel)
    entry = {"trials": store.describe_file(root, rel, n, 0, n - 1)}
    if trajectories is not None:
        (root / "trajectories").mkdir()
        rel_j = f"trajectories/{name}.parquet"
        pq.write_table(trajectories, root / rel_j)
        entry["trajectories"] = store.describe_file(root, rel_j, trajectories.num_rows)
    manifest = {"digest": "0" * 16, "study": {"seed": 1, **study}, "seed": 1, "n_trials": n, "chunk_trials": n,
                "environment": store.environment(), "chunks": {name: entry}}
    store.write_manifest(root, manifest)
    return root


# ---- capture-rate intervals


@pytest.mark.parametrize("k, n", [(0, 10), (10, 10), (5, 10), (1, 3), (97, 100)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_interval_holds_the_estimate():
    for n in range(1, 80):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_wilson_interval_textbook_values():
    # Newcombe (1998), Table I: 0/10 -> (0, 0.2775); 10/10 -> (0.7225, 1); 5/10 -> (0.2366, 0.7634)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=5e-5)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=5e-5)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=5e-5)


# ---- per-cell statistics


def test_cell_statistics_against_numpy():
    rng = np.random.default_rng(3)
    n = 257
    outcome = rng.choice(["docked", "collision", "timeout", "diverged"], size=n, p=[0.7, 0.15, 0.1, 0.05])
    reason = np.where(outcome == "collision", rng.choice(["keepout", "hard_contact"], size=n), "")
    fuel = rng.gamma(2.0, 0.02, n)
    closest = rng.uniform(0, 1, n)
    table = trials_table([{"label": "deliberative", "n": n, "outcome": outcome, "collision_reason": reason,
                           "fuel_l1_mps": fuel, "closest_approach_m": closest}])
    (c,) = cell_stats(connect_table(table), {"archs": ["deliberative"]})
    docked = outcome == "docked"
    assert (c["n_docked"], c["n_keepout"], c["n_hard_contact"], c["n_timeout"], c["n_diverged"]) == (
        docked.sum(), ((outcome == "collision") & (reason == "keepout")).sum(),
        ((outcome == "collision") & (reason == "hard_contact")).sum(), (outcome == "timeout").sum(), (outcome == "diverged").sum())
    assert c["capture_rate_ci95"] == pytest.approx(wilson_interval(int(docked.sum()), n))
    f = fuel[docked] * 100
    assert c["fuel_l1_cm_s"] == pytest.approx(f.mean())
    assert c["fuel_l1_cm_s__sd"] == pytest.approx(f.std(ddof=1))
    assert c["fuel_l1_cm_s__se"] == pytest.approx(f.std(ddof=1) / np.sqrt(f.size))
    assert [c["fuel_l1_cm_s__p05"], c["fuel_l1_cm_s__p50"], c["fuel_l1_cm_s__p95"]] == pytest.approx(np.percentile(f, [5, 50, 95]))
    assert c["fuel_l1_cm_s__max"] == pytest.approx(f.max())
    # closest approach is over every trial, collisions included
    ca = closest * 100
    assert c["closest_approach_cm"] == pytest.approx(ca.mean())
    assert [c["closest_approach_cm__p05"], c["closest_approach_cm__p95"]] == pytest.approx(np.percentile(ca, [5, 95]))


def test_grid_cells_per_initial_condition_dispersed_cells_pooled():
    ics_m = np.array([[2.54, 0.0, 0.0], [12.7, 1.27, 0.94]])
    cells = [{"label": "deliberative", "n": 10, "ic_index": i, "r0_m": ics_m[i], "draw_id": np.arange(10) + 10 * i} for i in range(2)]
    grid = cell_stats(connect_table(trials_table(cells)), {"archs": ["deliberative"]})
    assert [c["ic_label"] for c in grid] == ["254,0,0", "1270,127,94"]  # rounded to 1e-6 cm, no 2.54 * 100 = 254.00000000000003
    n = 40
    r0 = np.random.default_rng(1).uniform(2.0, 3.0, (n, 3))
    drawn = trials_table([{"label": "deliberative", "n": n, "ic_index": np.arange(n), "r0_m": r0}])
    (c,) = cell_stats(connect_table(drawn), {"archs": ["deliberative"], "ics": {"sampler": "lhs"}})
    assert c["ic_group"] == "dispersed" and c["n_trials"] == n


# ---- paired differences


def test_paired_bootstrap_interval_covers_true_difference_and_pairs_by_draw():
    rng = np.random.default_rng(11)
    n = 400
    base_fuel = rng.lognormal(np.log(0.05), 0.8, n)  # widely spread across draws: only pairing removes it
    true_diff_cm_s = 0.5
    b_fuel = base_fuel + true_diff_cm_s / 100 + rng.normal(0, 0.0005, n)
    b_outcome = np.where(np.arange(n) < 20, "timeout", "docked")  # 20 draws docked only by the first label
    perm = rng.permutation(n)  # the second label's rows in another order: pairs come from draw_id, not row order
    table = trials_table([
        {"label": "a", "arch": "deliberative", "n": n, "fuel_l1_mps": base_fuel, "time_s": np.full(n, 500.0)},
        {"label": "b", "arch": "deliberative", "n": n, "fuel_l1_mps": b_fuel[perm], "outcome": b_outcome[perm],
         "draw_id": np.arange(n)[perm], "time_s": np.full(n, 500.0)},
    ])
    con = connect_table(table)
    cell_stats(con, {"archs": [{"name": "deliberative", "label": "a"}, {"name": "deliberative", "label": "b"}]})
    (p,) = paired_differences(con, {"archs": [{"name": "deliberative", "label": "a"}, {"name": "deliberative", "label": "b"}]})["pairs"]
    assert (p["label_a"], p["label_b"], p["n_common"], p["n_both_docked"], p["n_only_a_docked"]) == ("a", "b", n, n - 20, 20)
    lo, hi = p["fuel_l1_cm_s"]["ci95"]
    assert lo < true_diff_cm_s < hi and lo > 0
    assert hi - lo < 0.05  # an unpaired comparison of these spreads would be about 100x wider
    assert p["time_s"]["mean"] == 0.0
    # the same trials give the same interval (fixed-seed bootstrap)
    assert paired_differences(con, {"archs": ["a", "b"]})["pairs"][0]["fuel_l1_cm_s"]["ci95"] == [lo, hi]


def test_paired_interval_includes_zero_without_a_difference():
    rng = np.random.default_rng(5)
    n = 300
    fuel = rng.lognormal(np.log(0.05), 0.5, n)
    table = trials_table([
        {"label": "a", "n": n, "fuel_l1_mps": fuel},
        {"label": "b", "n": n, "fuel_l1_mps": fuel + rng.normal(0, 0.001, n)},
    ])
    con = connect_table(table)
    cell_stats(con)
    (p,) = paired_differences(con, {"archs": ["a", "b"]})["pairs"]
    lo, hi = p["fuel_l1_cm_s"]["ci95"]
    assert lo < 0 < hi


# ---- which sections a study gets


def _paper_like_cells(labels_archs, sensors=(("exact", "none"),), ics_m=((2.54, 1.27, 0.94),), n=8, approach="rbar"):
    cells = []
    for lab, arch in labels_archs:
        for sensor, filt in sensors:
            for i, r0 in enumerate(ics_m):
                cells.append({"label": lab, "arch": arch, "sensor": sensor, "filter": filt, "ic_index": i, "r0_m": r0, "n": n,
                              "approach": approach, "draw_id": i * n + np.arange(n)})
    return cells


@pytest.mark.slow
def test_custom_labels_have_no_paper_tables_and_no_reactive_block(tmp_path):
    archs = [{"name": "reactive", "label": "reactive-gain2", "params": {"gain": 2.0}}, {"name": "myplugin", "label": "myplugin"}]
    cells = _paper_like_cells([("reactive-gain2", "reactive"), ("myplugin", "myplugin")], ics_m=((12.7, 1.27, 0.94), (2.54, 0.0, 0.0)))
    table = trials_table(cells)
    assert paper_tables(cell_stats(connect_table(table), {"archs": archs})) == {}
    root = write_study(tmp_path / "custom", table, {"name": "custom", "archs": archs, "profiles": ["paper"]})
    html_path, js_path = build_report(root)
    rep = json.loads(js_path.read_text())
    page = html_path.read_text()
    assert rep["tables"] == {}
    assert "Reactive" not in page and "Table I" not in page and "Fig. 9" not in page
    assert "reactive-gain2" in page and "myplugin" in page
    (pair,) = [p for p in rep["paired"] if p["ic_label"] == "1270,127,94"]
    assert (pair["label_a"], pair["label_b"]) == ("reactive-gain2", "myplugin")
    assert page.count("data:image/png;base64,") >= 3  # capture rates, distributions, fuel-time fronts


@pytest.mark.slow
def test_custom_study_with_trajectories_draws_each_label_speed(tmp_path):
    cells = _paper_like_cells([("mine-a", "myplugin"), ("mine-b", "myplugin")])
    table = trials_table(cells)
    steps = 50
    t = np.arange(steps) * 1.0
    rows = {}
    for trial in (0, 8):  # the first trial of each label
        x = 2.54 - 0.02 * t
        for k, v in {"trial_id": np.full(steps, trial), "t_s": t, "x_m": x, "y_m": np.zeros(steps), "z_m": np.zeros(steps),
                     "vx_mps": np.full(steps, -0.02), "vy_mps": np.zeros(steps), "vz_mps": np.zeros(steps)}.items():
            rows.setdefault(k, []).append(v)
    traj = pa.table({k: np.concatenate(v) for k, v in rows.items()})
    root = write_study(tmp_path / "traj", table, {"name": "traj", "archs": [{"name": "myplugin", "label": "mine-a"},
                                                                          {"name": "myplugin", "label": "mine-b"}]}, traj)
    rep = json.loads(build_report(root)[1].read_text())
    assert any(t.startswith("Speed against distance to the port") for t in rep["figures"]["paper"])
    assert not any(t.startswith("Fig.") for t in rep["figures"]["paper"])


@pytest.mark.slow
def test_paper_tables_use_only_unlabelled_builtins(tmp_path):
    cells = _paper_like_cells([("deliberative", "deliberative"), ("reactive-fast", "reactive")],
                              ics_m=((12.7, 1.27, 0.94), (2.54, 0.0, 0.0)))
    table = trials_table(cells)
    tabs = paper_tables(cell_stats(connect_table(table), {"archs": ["deliberative", {"name": "reactive", "label": "reactive-fast"}]}))
    assert set(tabs) == {"paper"}
    assert tabs["paper"]["table_III"] == {} and set(tabs["paper"]["table_II"]) == {"exact"}
    assert all(set(row) == {"deliberative_time_s", "deliberative_fuel_l1_cm_s"} for row in tabs["paper"]["table_I"].values())
    root = write_study(tmp_path / "half", table, {"name": "half", "profiles": ["paper"],
                                                  "archs": ["deliberative", {"name": "reactive", "label": "reactive-fast"}]})
    page = build_report(root)[0].read_text()
    assert "Table I:" in page and "Table II:" in page
    assert "Reactive" not in page and "Table III" not in page


def test_builtin_with_own_parameters_is_not_the_papers():
    cells = _paper_like_cells([("deliberative", "deliberative"), ("reactive", "reactive")], ics_m=((12.7, 1.27, 0.94),))
    archs = ["deliberative", {"name": "reactive", "params": {"gain": 3.0}}]
    tabs = paper_tables(cell_stats(connect_table(trials_table(cells)), {"archs": archs}), {"archs": archs})
    assert set(tabs["paper"]["table_II"]) == {"exact"} and tabs["paper"]["table_III"] == {}


def test_vbar_study_has_no_paper_tables():
    cells = _paper_like_cells([("deliberative", "deliberative"), ("reactive", "reactive")], ics_m=((1.27, 12.7, 0.94),),
                              approach="vbar")
    assert paper_tables(cell_stats(connect_table(trials_table(cells)), {"archs": ["deliberative", "reactive"]})) == {}


@pytest.mark.slow
def test_dispersed_study_report_has_the_map(tmp_path):
    n = 60
    rng = np.random.default_rng(2)
    r0 = np.column_stack([rng.uniform(2, 4, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    outcome = np.where(np.arange(n) % 10 == 0, "collision", "docked")
    laser_error = rng.uniform(0, 1, n)
    cells = [{"label": lab, "n": n, "ic_index": np.arange(n), "r0_m": r0, "outcome": outcome,
              "params": {"laser_error": laser_error}} for lab in ("deliberative", "reactive")]
    root = write_study(tmp_path / "disp", trials_table(cells),
                       {"name": "disp", "archs": ["deliberative", "reactive"], "ics": {"sampler": "sobol"}, "profiles": ["paper"]})
    html_path, js_path = build_report(root)
    rep = json.loads(js_path.read_text())
    assert rep["tables"] == {} and [c["ic_label"] for c in rep["cells"]] == ["dispersed", "dispersed"]
    assert any("initial positions" in t for t in rep["figures"]["paper"])
    assert rep["cells"][0]["n_keepout"] == n // 10
    assert rep["parameters"]["laser_error"] == {"min": pytest.approx(laser_error.min()), "max": pytest.approx(laser_error.max())}


def _images(html_path) -> list[str]:
    return re.findall(r"data:image/png;base64,([^']+)'", html_path.read_text())


@pytest.mark.slow
def test_figures_drawn_by_worker_processes_are_the_figures_drawn_here(tmp_path):
    n = 40
    rng = np.random.default_rng(5)
    r0 = np.column_stack([rng.uniform(2, 4, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    cells = [{"label": lab, "n": n, "ic_index": np.arange(n), "r0_m": r0, "outcome": np.full(n, "docked")}
             for lab in ("deliberative", "reactive")]
    root = write_study(tmp_path / "disp", trials_table(cells),
                       {"name": "disp", "archs": ["deliberative", "reactive"], "ics": {"sampler": "sobol"}, "profiles": ["paper"]})
    here = _images(build_report(root, workers=1)[0])
    pooled = _images(build_report(root, workers=2)[0])
    assert len(here) >= 4 and pooled == here


def test_a_figure_whose_worker_failed_is_drawn_here():
    import pickle
    from concurrent.futures import Future
    from concurrent.futures.process import BrokenProcessPool

    def figure():
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.plot([0, 1, 2], [1, 0, 2])
        return fig

    failed = Future()
    failed.set_exception(BrokenProcessPool("a worker was killed"))
    assert bytes(figures.Rendering(failed, pickle.dumps(figure()))) == figures._png(figure())


# ---- figures and their axes


def test_pareto_front_against_brute_force():
    rng = np.random.default_rng(4)
    a, b = rng.uniform(size=200), rng.uniform(size=200)
    dominated = [(np.any((a <= a[i]) & (b <= b[i]) & ((a < a[i]) | (b < b[i])))) for i in range(a.size)]
    assert set(pareto_front(a, b).tolist()) == set(np.flatnonzero(~np.array(dominated)).tolist())


def test_velocity_axis_does_not_magnify_ripple():
    # an exact-sensor approach at a steady 2.53 cm/s with 1e-3 cm/s numerical ripple
    n = 500
    t = np.linspace(0, 500, n)
    x_m = 2.54 - 0.0253 * t / 10
    speed_mps = 0.0253 + 1e-5 * np.sin(t)
    tr = {"x_m": x_m, "y_m": np.zeros(n), "z_m": np.zeros(n), "vx_mps": -speed_mps, "vy_mps": np.zeros(n), "vz_mps": np.zeros(n)}
    fig = figures.velocity_profile_figure({("deliberative", "exact", "none"): tr}, [("deliberative", "exact", "none")], "speed", "t")
    lo, hi = fig.axes[0].get_ylim()
    plt.close(fig)
    assert hi - lo >= figures.SPEED_FLOOR_CM_S
    assert lo <= 2.53 - 1e-3 and hi >= 2.53 + 1e-3
    # a real change of speed keeps its own span
    lim = figures.velocity_axis_limits(np.linspace(10.0, 2.0, 50), nonnegative=True)
    assert lim[0] <= 2.0 and lim[1] >= 10.0 and lim[1] - lim[0] < 10.0


def test_min_span_limits_stay_nonnegative():
    lo, hi = min_span_limits(np.array([0.01, 0.012]), floor=0.5, nonnegative=True)
    assert lo == 0.0 and hi == pytest.approx(0.5)


def test_ranking_pools_initial_conditions_and_orders_by_capture_then_fuel():
    from proxops.report.tables import rankings

    g = np.random.default_rng(5)
    cells = []
    for ic in (0, 1):  # two initial conditions, pooled by the ranking
        cells.append({"label": "frugal", "ic_index": ic, "n": 20, "fuel_l1_mps": g.normal(0.02, 0.001, 20)})
        cells.append({"label": "thirsty", "ic_index": ic, "n": 20, "fuel_l1_mps": g.normal(0.05, 0.001, 20)})
        cells.append({"label": "clumsy", "ic_index": ic, "n": 20, "fuel_l1_mps": g.normal(0.01, 0.001, 20),
                      "outcome": ["docked"] * 15 + ["collision"] * 5})
    table = trials_table(cells)
    (group,) = rankings(connect_table(table))
    rows = {r["label"]: r for r in group["rows"]}
    assert [r["label"] for r in group["rows"]] == ["frugal", "thirsty", "clumsy"]  # full capture first, then less fuel
    assert rows["clumsy"]["n_trials"] == 40 and rows["clumsy"]["capture_rate"] == 0.75
    assert rows["clumsy"]["fuel_l1_cm_s__rank"] == 1 and rows["clumsy"]["capture_rate__rank"] == 2
    fuel = table.column("fuel_l1_mps").to_numpy()[np.array(table.column("label").to_pylist()) == "frugal"] * 100
    lo, hi = rows["frugal"]["fuel_l1_cm_s__ci95"]
    half = 1.959963984540054 * fuel.std(ddof=1) / np.sqrt(fuel.size)
    assert rows["frugal"]["fuel_l1_cm_s"] == pytest.approx(fuel.mean()) and hi - lo == pytest.approx(2 * half)
    assert rows["clumsy"]["capture_rate_ci95"] == pytest.approx(list(wilson_interval(30, 40)))


def test_navigation_error_is_the_rms_estimate_error_per_cell():
    table = trials_table([{"label": "d", "sensor": "laser", "filter": "none", "n": 2},
                          {"label": "d", "sensor": "laser", "filter": "cw-kalman", "n": 2},
                          {"label": "d", "sensor": "exact", "n": 1}])
    con = connect_table(table)
    steps, rows = 50, []
    offsets = {0: 0.01, 1: 0.01, 2: 0.002, 3: 0.002, 4: 0.0}  # per trial: a constant estimate error along y, m
    for trial, off in offsets.items():
        x = np.linspace(2.5, 0.2, steps)
        est = np.where(np.arange(steps) < 3, np.nan, x)  # no estimate before the first fix
        rows.append({"trial_id": np.full(steps, trial), "x_m": x, "y_m": np.zeros(steps), "z_m": np.zeros(steps),
                     "est_x_m": est, "est_y_m": np.full(steps, off), "est_z_m": np.zeros(steps)})
    con.register("trajectories", pa.table({k: np.concatenate([r[k] for r in rows]) for k in rows[0]}))
    got = {(r["sensor"], r["filter"]): r for r in figures.navigation_errors(con, "trials", "paper", "rbar")}
    assert set(got) == {("laser", "none"), ("laser", "cw-kalman")}  # the exact sensor is left out
    assert got[("laser", "none")]["rms_m"] == pytest.approx(0.01) and got[("laser", "cw-kalman")]["rms_m"] == pytest.approx(0.002)
    assert got[("laser", "none")]["n_steps"] == 2 * (steps - 3)
    assert figures.navigation_error_figure(list(got.values()), "t")[:8] == b"\x89PNG\r\n\x1a\n"


# ---- a report people can read: summary, contents, compact cells, fronts per starting state, dispersions


def _dispersed_study(tmp_path, n=400, seed=8):
    """A dispersed study of two labels on common draws: capture depends on laser_error alone (docked below 0.5),
    fuel on thruster_error alone (fuel = thruster_error + noise + 5 cm/s, noise chosen so that S1 = 0.8)."""
    rng = np.random.default_rng(seed)
    laser = rng.uniform(0.0, 1.0, n)
    thruster = rng.uniform(0.0, 1.0, n)
    r0 = np.column_stack([rng.uniform(2, 4, n), rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)])
    outcome = np.where(laser < 0.5, "docked", "timeout")
    noise_sd = np.sqrt(1 / 48)  # var(thruster) = 1/12: S1 = (1/12) / (1/12 + 1/48) = 0.8
    cells = [{"label": lab, "profile": "physical", "n": n, "ic_index": np.arange(n), "r0_m": r0, "outcome": outcome,
              "fuel_l1_mps": (thruster + rng.normal(0, noise_sd, n) + 5.0 + extra) / 100,
              "params": {"laser_error": laser, "thruster_error": thruster}} for lab, extra in (("alpha", 0.0), ("beta", 1.0))]
    study = {"name": "disp", "archs": [{"name": "deliberative", "label": "alpha"}, {"name": "deliberative", "label": "beta"}],
             "ics": {"sampler": "sobol"}, "profiles": ["physical"]}
    return write_study(tmp_path / "disp", trials_table(cells), study), laser, thruster, outcome, cells


@pytest.mark.slow
def test_report_opens_with_a_summary_and_a_table_of_contents(tmp_path):
    root, *_ = _dispersed_study(tmp_path)
    html_path, js_path = build_report(root)
    page, rep = html_path.read_text(), json.loads(js_path.read_text())
    ids = re.findall(r"<h[23] id='([^']+)'>", page)
    toc = page[page.index("<nav class='toc'>"):page.index("</nav>")]
    assert ids and re.findall(r"href='#([^']+)'", toc) == ids  # every section, in page order
    summary = page[page.index("id='summary'"):page.index("<h2", page.index("id='summary'"))]
    assert page.index("<nav class='toc'>") < page.index("id='summary'") < page.index("id='profile-physical'")
    (group,) = rep["ranking"]
    assert [lab for lab in re.findall(r"<td class='l'[^>]*>([^<]+)</td>", summary)] == [r["label"] for r in group["rows"]]
    assert [r["label"] for r in group["rows"]] == ["alpha", "beta"]  # the same capture, alpha spends 1 cm/s less


@pytest.mark.slow
def test_mean_and_standard_error_cells_do_not_wrap(tmp_path):
    root, *_ = _dispersed_study(tmp_path)
    page = build_report(root)[0].read_text()
    cells = re.findall(r"<td[^>]*>([^<]*&plusmn;[^<]*)</td>", page)
    assert cells and not [c for c in cells if re.search(r"\s&plusmn;|&plusmn;\s", c)]  # no breakable space around the sign
    assert re.search(r"td\{[^}]*white-space:nowrap", page)


@pytest.mark.slow
def test_pareto_fronts_compare_labels_per_initial_condition(tmp_path):
    # at the near state "quick" beats "slow" in both; at the far one "slow" is cheaper and "quick" faster; "waste"
    # is beaten everywhere. Pooled single trials would put the near state's trials on every front.
    ics_m = ((2.54, 0.0, 0.0), (12.7, 0.0, 0.0))
    means = {("quick", 0): (100.0, 0.02), ("slow", 0): (120.0, 0.03), ("waste", 0): (130.0, 0.05),
             ("quick", 1): (500.0, 0.04), ("slow", 1): (560.0, 0.025), ("waste", 1): (600.0, 0.05)}
    g = np.random.default_rng(1)
    cells = [{"label": lab, "ic_index": ic, "r0_m": ics_m[ic], "n": 30, "draw_id": ic * 30 + np.arange(30),
              "time_s": t + g.normal(0, 1.0, 30), "fuel_l1_mps": f + g.normal(0, 0.0005, 30)} for (lab, ic), (t, f) in means.items()]
    root = write_study(tmp_path / "grid", trials_table(cells), {"name": "grid", "archs": ["quick", "slow", "waste"]})
    html_path, js_path = build_report(root)
    rep = json.loads(js_path.read_text())
    fronts = {f["ic_label"]: f["front"] for f in rep["pareto"]}
    assert fronts == {"254,0,0": ["quick"], "1270,0,0": ["quick", "slow"]}
    assert any("Pareto front" in t for t in rep["figures"]["paper"])


def test_navigation_error_is_the_mean_over_recorded_trials_with_an_interval():
    table = trials_table([{"label": "d", "sensor": "laser", "filter": "kalman", "n": 4}])
    con = connect_table(table)
    offsets_m, steps = [0.01, 0.02, 0.03, 0.06], [10, 40, 20, 30]  # a constant error per trial, unequal lengths
    rows = [{"trial_id": np.full(s, i), "x_m": np.linspace(2.5, 0.2, s), "y_m": np.zeros(s), "z_m": np.zeros(s),
             "est_x_m": np.linspace(2.5, 0.2, s), "est_y_m": np.full(s, off), "est_z_m": np.zeros(s)}
            for i, (off, s) in enumerate(zip(offsets_m, steps))]
    con.register("trajectories", pa.table({k: np.concatenate([r[k] for r in rows]) for k in rows[0]}))
    (got,) = figures.navigation_errors(con, "trials", "paper", "rbar")
    assert got["n_trials"] == 4 and got["rms_m"] == pytest.approx(np.mean(offsets_m))  # each trial weighs the same
    lo, hi = got["rms_m__ci95"]
    assert min(offsets_m) <= lo < np.mean(offsets_m) < hi <= max(offsets_m)  # a skewed positive error: never below zero
    assert figures.navigation_errors(con, "trials", "paper", "rbar")[0]["rms_m__ci95"] == [lo, hi]  # a seeded bootstrap
    assert (got["rms_m__min"], got["rms_m__max"]) == pytest.approx((0.01, 0.06))


@pytest.mark.slow
def test_capture_and_fuel_per_bin_of_each_dispersed_parameter(tmp_path):
    from proxops.report.dispersion import parameter_effects

    root, laser, thruster, outcome, cells = _dispersed_study(tmp_path)
    rep = json.loads(build_report(root)[1].read_text())
    by_input = {e["input"]: e for e in rep["parameter_effects"]}
    assert {"laser_error", "thruster_error", "x0_cm"} <= set(by_input)
    laser_bins = by_input["laser_error"]["labels"]["alpha"]
    assert sum(b["n_trials"] for b in laser_bins) == laser.size
    for b in laser_bins:
        inside = (laser >= b["lo"]) & ((laser < b["hi"]) | (b["hi"] == laser.max()))
        assert b["n_trials"] == inside.sum() and b["n_docked"] == (inside & (outcome == "docked")).sum()
        assert b["capture_rate_ci95"] == pytest.approx(list(wilson_interval(b["n_docked"], b["n_trials"])))
        if b["hi"] <= 0.5:
            assert b["capture_rate"] == 1.0
        if b["lo"] >= 0.5:
            assert b["capture_rate"] == 0.0 and b["fuel_l1_cm_s"] is None
    fuel_cm_s = cells[0]["fuel_l1_mps"] * 100
    for b in by_input["thruster_error"]["labels"]["alpha"]:
        inside = (thruster >= b["lo"]) & ((thruster < b["hi"]) | (b["hi"] == thruster.max())) & (outcome == "docked")
        assert b["fuel_l1_cm_s"] == pytest.approx(fuel_cm_s[inside].mean())
    assert {"Capture rate against each drawn input", "Fuel against each drawn input"} <= {
        t.split(" (")[0] for t in rep["figures"]["physical"]}
    assert parameter_effects(connect_table(trials_table([{"label": "a", "n": 5}])), {}) == []  # nothing drawn, nothing binned


@pytest.mark.slow
def test_sensitivity_finds_the_input_each_metric_depends_on(tmp_path):
    root, _, _, outcome, _ = _dispersed_study(tmp_path)
    html_path, js_path = build_report(root)
    sens = json.loads(js_path.read_text())["sensitivity"]
    assert sens["note"] is None and "RBD-FAST" in sens["method"]
    assert {c["label"] for c in sens["cells"]} == {"alpha", "beta"}
    for c in sens["cells"]:
        captured, fuel = c["metrics"]["captured"]["S1"], c["metrics"]["fuel_l1_cm_s"]["S1"]
        assert captured["laser_error"] > 0.8 and abs(captured["thruster_error"]) < 0.1  # a step in laser_error alone
        assert fuel["thruster_error"] == pytest.approx(0.8, abs=0.1) and abs(fuel["laser_error"]) < 0.1
        assert c["metrics"]["captured"]["n"] == outcome.size and c["metrics"]["fuel_l1_cm_s"]["n"] == (outcome == "docked").sum()
    page = html_path.read_text()
    assert "id='sensitivity'" in page and "<code>thruster_error</code>" in page


@pytest.mark.slow
def test_a_study_that_draws_nothing_has_no_sensitivity(tmp_path):
    cells = _paper_like_cells([("deliberative", "deliberative"), ("reactive", "reactive")])
    root = write_study(tmp_path / "grid", trials_table(cells), {"name": "grid", "archs": ["deliberative", "reactive"]})
    rep = json.loads(build_report(root)[1].read_text())
    assert rep["sensitivity"]["cells"] == [] and rep["sensitivity"]["note"] and rep["parameter_effects"] == []


@pytest.mark.slow
def test_sensitivity_from_worker_processes_is_the_sensitivity_computed_here(tmp_path):
    root, *_ = _dispersed_study(tmp_path, n=128)
    here = json.loads(build_report(root, workers=1)[1].read_text())["sensitivity"]
    pooled = json.loads(build_report(root, workers=2)[1].read_text())["sensitivity"]
    assert here["cells"] and pooled == here
