"""The `physical` profile docks every grid initial condition with the exact sensor."""

import itertools

import numpy as np
import pytest

from proxops.paper_data import GRID_X_CM, GRID_Y_CM, GRID_Z_CM
from proxops.sim import Outcome, RunConfig, simulate

GRID_M = np.array(list(itertools.product(GRID_X_CM, GRID_Y_CM, GRID_Z_CM))) / 100.0


@pytest.mark.parametrize("arch", ["deliberative", "reactive"])
def test_grid_docks_within_paper_criteria(arch):
    res = simulate(RunConfig(profile="physical", arch=arch), GRID_M, seed=1)
    assert (res.outcome == Outcome.DOCKED).all(), res.outcome
    assert (res.metrics["miss_l2_m"] <= 0.01).all()
    assert (res.metrics["contact_speed_l2_mps"] <= 0.03).all()


@pytest.mark.slow
def test_free_drift_does_not_dock():
    res = simulate(RunConfig(profile="physical", arch="none", max_time_s=300.0), GRID_M[:3])
    assert (res.outcome == Outcome.TIMEOUT).all()
