"""The numba kernels give the same bits as the plain numpy paths they replace."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from proxops import _rows, rng
from proxops.cw import stm
from proxops.truth import thrusters

numba = pytest.importorskip("numba")


def test_cw6_kernel_equals_numpy():
    g = np.random.default_rng(0)
    r, v = g.normal(size=(5000, 3)) * 10, g.normal(size=(5000, 3)) * 0.05
    phi_t = stm(0.0011, 0.1).T.copy()
    a = _rows._cw6_numpy(r, v, phi_t)
    b = _rows.cw6(r, v, phi_t)
    assert _rows.cw6 is not _rows._cw6_numpy
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_uniform_kernel_equals_numpy():
    keys = rng.trial_keys(7, np.arange(3000))["thruster"]
    for step in (0, 1, 123456789):
        steps = np.full(keys.shape, step, np.int64)
        np.testing.assert_array_equal(rng._uniform_numpy(keys, steps, 6, 16), rng._uniform(keys, steps, 6, 16))
    mixed = np.arange(keys.size, dtype=np.int64) * 977  # one step per trial (vector environments)
    np.testing.assert_array_equal(rng._uniform_numpy(keys, mixed, 6, 16), rng._uniform(keys, mixed, 6, 16))


def test_paper_thruster_kernel_equals_numpy():
    th = thrusters.PaperThruster()
    m = th.min_speed_mps
    g = np.random.default_rng(1)
    n = 30000
    v = g.choice([0.0, 1e-3, 0.01, -0.02], (n, 3)) + g.choice([0.0, 0.3 * m, 0.7 * m, 2 * m, -0.7 * m], (n, 3))
    v_des = v + g.choice([0.0, 0.3 * m, 0.7 * m, -0.6 * m, 5 * m, 0.05], (n, 3))  # every branch of the rules
    v_des[::7] = g.normal(size=v_des[::7].shape) * 0.05
    u = g.uniform(-1, 1, (n, 6))
    np.testing.assert_array_equal(th.apply_numpy(v, v_des, u), thrusters._paper_thruster(th, v, v_des, u))


SCRIPT = """
import json, numpy as np
from proxops.sim import RunConfig, simulate
out = {}
for profile in ("paper", "physical"):
    for arch in ("deliberative", "reactive"):
        res = simulate(RunConfig(profile=profile, arch=arch, sensor="laser", filter="kalman", max_time_s=120.0),
                       np.array([[2.54, 1.27, 0.94], [2.54, 0.0, 0.0]]), seed=3)
        out[profile + arch] = {k: v.tolist() for k, v in res.metrics.items()}
print(json.dumps(out))
"""


def test_whole_trials_identical_with_and_without_numba():
    runs = []
    for flag in ("1", "0"):
        env = dict(os.environ, PROXOPS_NUMBA=flag)
        out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout))
    assert runs[0] == runs[1]


def test_imu_kernel_equals_numpy():
    from proxops.truth import imu as imu_mod

    imu = imu_mod.MemsIMU()
    g = np.random.default_rng(2)
    n = 20000
    dv = g.normal(size=(n, 3)) * g.choice([0.0, 1e-6, 1e-3, 0.02], (n, 1))
    dv[::5, 1:] = 0.0  # single-axis burns
    scale, bias = g.normal(size=(n, 3)) * 1e-3, g.normal(size=(n, 3)) * 3e-5
    u = g.uniform(-1, 1, (n, 3))
    assert imu_mod._report is not imu_mod.MemsIMU.report_numpy
    np.testing.assert_array_equal(imu.report_numpy(dv, scale, bias, u), imu_mod._report(imu, dv, scale, bias, u))


def test_physical_thruster_kernel_equals_numpy():
    th = thrusters.PhysicalThruster()
    g = np.random.default_rng(3)
    n = 30000
    dv = g.normal(size=(n, 3)) * g.choice([0.0, 0.5 * th.min_impulse_mps, 2 * th.min_impulse_mps, 1e-3, 0.1], (n, 3))
    dv[::11] = th.min_impulse_mps  # the threshold itself fires
    u = g.uniform(-1, 1, (n, 6))
    assert thrusters._physical_thruster is not thrusters.PhysicalThruster.apply_numpy
    np.testing.assert_array_equal(th.apply_numpy(dv, u), thrusters._physical_thruster(th, dv, u))


def test_symmetric_kernel_equals_numpy():
    keys = rng.trial_keys(8, np.arange(3000))["imu"]
    steps = np.arange(keys.size, dtype=np.int64) * 31
    for k, offset in ((3, 0), (6, 0), (2, 4)):
        np.testing.assert_array_equal(rng._symmetric_numpy(keys, steps, k, offset, 16), rng._symmetric(keys, steps, k, offset, 16))
    # and a draw is the same whether asked as symmetric or as uniform
    np.testing.assert_array_equal(rng._symmetric(keys, steps, 3, 0, 16), 2.0 * rng._uniform(keys, steps, 3, 16) - 1.0)


def test_dominant_behaviour_kernel_equals_argmax():
    from proxops.gnc.controllers import reactive

    g = np.random.default_rng(5)
    w = g.choice([0.0, 0.5, 1.0, 2.0], (20000, 5))  # many ties: the first maximum wins
    w[::97, 3] = np.nan  # numpy's argmax: the first NaN wins
    assert reactive._dominant is not reactive._dominant_numpy
    np.testing.assert_array_equal(reactive._dominant_numpy(w), reactive._dominant(w))


@pytest.mark.parametrize("masked", [False, True])
def test_diagnostics_kernel_equals_numpy(masked):
    from proxops import sim

    assert sim._track is not sim._track_numpy
    g = np.random.default_rng(3)
    n = 4000
    port, axis = np.array([0.127, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    r = port + g.normal(size=(n, 3)) * g.choice([0.05, 0.5, 5.0], size=(n, 1))  # far, near and at the port
    v = g.normal(size=(n, 3)) * 0.02
    closest = np.abs(g.normal(size=n)) * 2.0
    step = g.integers(0, 100, n)
    vmax = np.where(g.random(n) < 0.5, 0.0, np.abs(g.normal(size=n)) * 0.02)
    cone = g.integers(0, 5, n)
    running = g.random(n) < 0.7 if masked else None
    args = (r, v, port, axis, np.cos(np.radians(30.0)), 1.0, 1.0, step + 1, running, closest, step, vmax, cone)
    a, b = sim._track_numpy(*args), sim._track(*args)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert (a[0] < closest).any() and (a[2] > vmax).any() and (a[3] > cone).any()  # each output changed somewhere
    far = r * 100.0  # nobody near the port: speed and cone arrays come back unchanged
    c = sim._track(far, v, port, axis, 0.5, 1.0, 1.0, step + 1, running, closest, step, vmax, cone)
    assert c[2] is vmax and c[3] is cone
