"""The README's findings of the `physical` profile are the numbers the paper study gives: its cells at
(1270, 127, 94) cm are run again here (the same trials, draws and seeds as the study's) and each number the text
states is checked, as the text rounds it."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from proxops.study import runner
from proxops.study.chunk import run_chunk
from proxops.study.spec import builtin

pytestmark = pytest.mark.slow

README = Path(__file__).resolve().parents[1] / "README.md"
IC_CM = [1270.0, 127.0, 94.0]
EXACT_BURNS = (("imu_bias_mps2", 0.0), ("imu_scale_error", 0.0), ("imu_vrw_mps_per_sqrt_s", 0.0))
PAPER_R = (("kalman_r_m2", 0.0254**2), ("kalman_use_reported_sigma", False))


@pytest.fixture(scope="module")
def cells():
    """{(arch, sensor, filter, settings): (capture rate, mean fuel L1 cm/s, mean contact speed L2 cm/s) over docked}
    of the paper study's physical cells at `IC_CM`."""
    spec = builtin("paper")
    k = int(np.flatnonzero((spec.initial_conditions_cm() == IC_CM).all(axis=1))[0])
    wanted = {("deliberative", "exact", "none"): [()], ("reactive", "exact", "none"): [()],
              ("deliberative", "laser", "none"): [()], ("deliberative", "laser", "kalman"): [()],
              ("reactive", "laser", "none"): [(), EXACT_BURNS], ("reactive", "laser", "kalman"): [(), EXACT_BURNS, PAPER_R]}
    out = {}
    for t in runner.plan(spec):
        keep = t.ic_index == k
        key = (t.cfg.arch, t.cfg.sensor, t.cfg.filter)
        if not keep.any() or key not in wanted:
            continue
        fields = ("trial_ids", "draw_ids", "ic_index", "rep", "r0_m", "v0_mps")
        for settings in wanted[key]:
            task = dataclasses.replace(t, cfg=dataclasses.replace(t.cfg, params=tuple(sorted(settings))), params={},
                                       record=np.zeros(int(keep.sum()), bool), **{f: getattr(t, f)[keep] for f in fields})
            _, rows, _ = run_chunk(task)
            docked = np.asarray(rows["outcome_name"]) == "docked"
            assert docked.size == 100  # trials per cell, as the text says
            out[(*key, settings)] = (docked.mean(), np.asarray(rows["fuel_l1_mps"])[docked].mean() * 100,
                                     np.asarray(rows["contact_speed_l2_mps"])[docked].mean() * 100)
    return out


def _text() -> str:
    text = README.read_text()
    section = text[text.index("## Findings of the `physical` profile"):text.index("## Layout")]
    return " ".join(section.split())


def test_the_readme_findings_are_the_study_s_numbers(cells):
    text = _text()

    def has(fragment):
        assert fragment in text, f"README's findings should say {fragment!r}"

    rate = {k: v[0] for k, v in cells.items()}
    fuel = {k: v[1] for k, v in cells.items()}
    has(f"for {fuel['deliberative', 'exact', 'none', ()]:.1f} cm/s of fuel")
    assert cells["reactive", "exact", "none", ()][2] < 0.1
    has(f"({fuel['reactive', 'exact', 'none', ()]:.0f} cm/s of fuel)")
    has(f"about {fuel['deliberative', 'laser', 'none', ()]:.0f} cm/s of fuel")
    has(f"{fuel['deliberative', 'laser', 'kalman', ()]:.0f} cm/s with the Kalman filter. It still docks every trial")
    assert rate["deliberative", "laser", "none", ()] == rate["deliberative", "laser", "kalman", ()] == 1.0
    has(f"only {rate['reactive', 'laser', 'none', ()]:.0%} of its trials dock".replace("%", " %"))
    has(f"With the Kalman filter {rate['reactive', 'laser', 'kalman', ()]:.0%} dock, for about "
        f"{fuel['reactive', 'laser', 'kalman', ()]:.0f} cm/s".replace("%", " %", 1))
    exact_rates = {rate["reactive", "laser", "none", EXACT_BURNS], rate["reactive", "laser", "kalman", EXACT_BURNS]}
    has(f"it docks {min(exact_rates):.0%} of its trials ({fuel['reactive', 'laser', 'none', EXACT_BURNS]:.0f} and "
        f"{fuel['reactive', 'laser', 'kalman', EXACT_BURNS]:.0f} cm/s without and with the filter)".replace("%", " %", 1))
    has(f"{rate['reactive', 'laser', 'kalman', PAPER_R]:.0%} dock, because".replace("%", " %"))

