"""Regression: the `paper` profile reproduces the paper's Tables I-III (SPEC.md)."""

import numpy as np
import pytest

from proxops.paper_data import PRINTED_STEP, TABLE_COLUMNS, TABLE_I, TABLE_II, TABLE_III, TABLES_IC_CM
from proxops.sim import RunConfig, simulate
from proxops.summary import summarize

N = 100


def run_cell(arch, ic_cm, sensor="exact", filt="none", seed=2026):
    r0 = np.tile(np.array(ic_cm) / 100.0, (N, 1))
    res = simulate(RunConfig(profile="paper", arch=arch, sensor=sensor, filter=filt), r0, seed=seed)
    s = summarize(res.outcome, res.metrics)
    assert s["n_captured"] == N
    return s


def within_truncated(value, printed, step, tol):
    """True if `value` lies within `tol` of the printed interval [printed, printed + step)."""
    return printed - tol <= value <= printed + step + tol


@pytest.mark.parametrize("ic", list(TABLE_I))
def test_table_i(ic):
    # Exact sensor, noisy thrusters, mean of 100: times within 0.15 s, fuel within 0.015 cm/s.
    dt, df, rt, rf = TABLE_I[ic]
    for arch, t_pub, f_pub in (("deliberative", dt, df), ("reactive", rt, rf)):
        s = run_cell(arch, ic)["summary"]
        assert abs(s["time_s"] - t_pub) <= 0.15, (arch, ic, s["time_s"], t_pub)
        assert within_truncated(s["fuel_l1_cm_s"], f_pub, 0.01, 0.015 - 0.01), (arch, ic, s["fuel_l1_cm_s"], f_pub)


@pytest.mark.parametrize("arch,table", [("deliberative", TABLE_II), ("reactive", TABLE_III)])
@pytest.mark.parametrize("filt", ["none", "kalman"])
def test_laser_rows_within_three_standard_errors(arch, table, filt):
    s = run_cell(arch, TABLES_IC_CM, "laser", filt)
    printed = table[("laser", filt)]
    for col, pub in zip(TABLE_COLUMNS, printed):
        mean, se = s["summary"][col], s["stderr"][col]
        # 3 standard errors of our 100-trial mean, plus the last printed digit's own resolution
        tol = 3.0 * se + 0.5 * PRINTED_STEP[col]
        assert within_truncated(mean, pub, PRINTED_STEP[col], tol), (arch, filt, col, mean, se, pub)


@pytest.mark.parametrize("arch,table", [("deliberative", TABLE_II), ("reactive", TABLE_III)])
def test_exact_rows_of_tables_ii_and_iii_all_columns(arch, table):
    # Time, Fuel, Distance (|y|+|z| at capture) and Rate (L1 contact speed) of the exact-sensor rows.
    s = run_cell(arch, TABLES_IC_CM)
    for col, pub in zip(TABLE_COLUMNS, table[("exact", "none")]):
        mean, se = s["summary"][col], s["stderr"][col]
        tol = 3.0 * se + 0.5 * PRINTED_STEP[col]
        assert within_truncated(mean, pub, PRINTED_STEP[col], tol), (arch, col, mean, se, pub)
