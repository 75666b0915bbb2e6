"""A user's controller written as a per-trial kernel (`proxops.gnc.controllers.kernel`): the fused loop, the
compiled per-step loop and plain Python give the same bits; memory is kept; a kernel numba cannot compile
stops the run with exit status 2 naming its file."""

import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from typer.testing import CliRunner

from proxops.cli import app
from proxops.gnc.controllers import register, unregister
from proxops.gnc.controllers.kernel import KernelController, KernelError
from proxops.sim import Model, RunConfig, simulate

pytestmark = pytest.mark.slow  # numba compiles the fused loop for kernels (cached): minutes on a fresh checkout


def tiring(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
    """Toward the port at s[0] m/s for the first s[1] plans, then at half that; mem[0] counts the plans, mem[1]
    holds the step of the latest."""
    if not ok:
        return 0.0, 0.0, 0.0, 0, False, 1, mem
    t0, t1, t2 = s[2] - x0, s[3] - x1, s[4] - x2
    dist = math.sqrt((t0 * t0 + t1 * t1) + t2 * t2)
    tired = mem[0] >= s[1]
    f = (0.5 * s[0] if tired else s[0]) / max(dist, 1e-9)
    return t0 * f, t1 * f, t2 * f, 1 if tired else 0, True, 10, (mem[0] + 1.0, float(step), mem[2], mem[3], mem[4])


@pytest.fixture(scope="module")
def arch():
    @register("test-tiring")
    def make(ctx):
        return KernelController("test-tiring", tiring, (0.02, 20.0, *ctx.port_lvlh_m), memory=("plans", "last"),
                                mode_names=("fresh", "tired"))

    yield "test-tiring"
    unregister("test-tiring")


R0 = np.array([[2.54, 1.27, 0.94], [3.0, -0.5, 0.2], [1.5, 0.8, -0.6], [4.0, 0.0, 0.0]] * 8)


def _columns(res):
    return {"outcome": res.outcome, **res.metrics}


def test_routes_agree_to_the_bit(arch, monkeypatch):
    cfg = RunConfig(profile="physical", arch=arch, sensor="laser", filter="kalman")
    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    fused = simulate(cfg, R0, seed=3, parallel=False)
    stepped = simulate(cfg, R0, seed=3, fused=False, coast_jumps=False)
    monkeypatch.setenv("PROXOPS_NUMBA", "0")
    plain = simulate(cfg, R0, seed=3)
    assert set(np.unique(fused.outcome)) == {1}  # they dock
    assert (fused.metrics["n_burns"] > 20).all()  # every trial tired: its memory took part
    for other in (stepped, plain):
        for name, col in _columns(fused).items():
            np.testing.assert_array_equal(col, _columns(other)[name], err_msg=name)


def test_memory_reaches_the_kernel(arch, monkeypatch):
    """A kernel whose memory were dropped would never tire: every burn at full speed, fewer steps."""
    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    cfg = RunConfig(profile="physical", arch=arch, sensor="exact")
    res = simulate(cfg, R0[:1], seed=1, record=True, parallel=False)
    t, mode = res.trajectory["t_s"], res.trajectory["mode"]  # calls every 10 steps from step 0: the 21st at 200
    tired = t >= (200 - 0.5) * Model.build(cfg).profile.dt_s
    assert (mode[~tired] == "fresh").all() and (mode[tired] == "tired").all() and tired.any()


@pytest.mark.parametrize(("body", "says"), [
    ("return x0.speed, 0.0, 0.0, 0, True, 1, mem", "does not compile"),  # a float has no attribute
    ("return {'v': x0}, 0.0, 0.0, 0, True, 1, mem", "not (vx, vy, vz"),  # compiles, returns a dict
    ("return 0.0, 0.0, 0.0, 0, True, 1, (x0,)", "not (vx, vy, vz"),  # one float of memory
])
def test_a_kernel_numba_cannot_compile_exits_2(tmp_path, body, says):
    bad = tmp_path / "bad_kernel.py"
    bad.write_text(textwrap.dedent(f'''
        from proxops.gnc.controllers import register
        from proxops.gnc.controllers.kernel import KernelController

        def command(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
            {body}

        @register("bad-kernel")
        def make(ctx):
            return KernelController("bad-kernel", command)
    '''))
    res = CliRunner().invoke(app, ["run", "--controller", str(bad), "--trials", "1"], env={"PROXOPS_NUMBA": "1", "COLUMNS": "500"})
    assert res.exit_code == 2, res.output
    text = " ".join(res.output.replace("│", " ").split())
    assert "bad_kernel.py" in text and says in text


def test_settings_and_memory_limits():
    with pytest.raises(KernelError, match="64"):
        KernelController("big", tiring, np.zeros(65))
    with pytest.raises(KernelError, match="at most 5"):
        KernelController("many", tiring, (), memory=tuple("abcdef"))


def steady(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
    """Toward the port at s[0] m/s throughout (`tiring`'s settings and memory, another law)."""
    if not ok:
        return 0.0, 0.0, 0.0, 0, False, 1, mem
    t0, t1, t2 = s[2] - x0, s[3] - x1, s[4] - x2
    f = s[0] / max(math.sqrt((t0 * t0 + t1 * t1) + t2 * t2), 1e-9)
    return t0 * f, t1 * f, t2 * f, 0, True, 10, (mem[0] + 1.0, float(step), mem[2], mem[3], mem[4])


def test_one_fused_loop_runs_each_kernel_it_is_given(arch, monkeypatch):
    """Two kernels through the one compiled loop (a kernel is an argument of it, not compiled into it): each run
    is its own kernel's, the bits of that kernel on the per-step route."""
    monkeypatch.setenv("PROXOPS_NUMBA", "1")
    other = "test-steady"

    @register(other)
    def make(ctx):
        return KernelController(other, steady, (0.02, 20.0, *ctx.port_lvlh_m), memory=("plans", "last"))

    try:
        cfgs = [RunConfig(profile="physical", arch=a, sensor="exact") for a in (arch, other)]
        fused = [simulate(c, R0[:4], seed=2, parallel=False) for c in cfgs]
        stepped = simulate(cfgs[1], R0[:4], seed=2, fused=False, coast_jumps=False)
    finally:
        unregister(other)
    # `steady` never tires: fewer, faster legs than `tiring`'s
    assert (fused[1].metrics["time_s"] < fused[0].metrics["time_s"]).all()
    for name, col in _columns(fused[1]).items():
        np.testing.assert_array_equal(col, _columns(stepped)[name], err_msg=name)


PROBE = textwrap.dedent('''
    import json, sys
    import numpy as np
    from proxops import _nb
    from proxops.gnc import plugins
    from proxops.sim import RunConfig, simulate

    plugins.load(sys.argv[1])
    res = simulate(RunConfig(profile="physical", arch="probe-kernel", sensor="exact"), np.array([[2.54, 1.27, 0.94]]),
                   seed=1, parallel=False)
    (loop,) = [d for (fn, _), d in _nb._entries.items() if fn is _nb._fused_kernel]
    print(json.dumps({"fuel": float(res.metrics["fuel_l1_mps"][0]), "compiled": sum(loop.stats.cache_misses.values())}))
''')


def test_an_edited_kernel_file_runs_its_new_code_with_the_cached_loop(tmp_path):
    probe, kernel = tmp_path / "probe.py", tmp_path / "probe_kernel.py"
    probe.write_text(PROBE)
    seen = []
    for speed in (0.02, 0.012):
        kernel.write_text(textwrap.dedent(f'''
            import math
            from proxops.gnc.controllers import register
            from proxops.gnc.controllers.kernel import KernelController

            def command(s, step, ok, x0, x1, x2, v0, v1, v2, mem):
                if not ok:
                    return 0.0, 0.0, 0.0, 0, False, 1, mem
                t0, t1, t2 = s[0] - x0, s[1] - x1, s[2] - x2
                f = {speed} / max(math.sqrt(t0 * t0 + t1 * t1 + t2 * t2), 1e-9)
                return t0 * f, t1 * f, t2 * f, 0, True, 10, mem

            @register("probe-kernel")
            def make(ctx):
                return KernelController("probe-kernel", command, ctx.port_lvlh_m)
        '''))
        out = subprocess.run([sys.executable, str(probe), str(kernel)], capture_output=True, text=True, timeout=900,
                             env={**os.environ, "PROXOPS_NUMBA": "1"})
        assert out.returncode == 0, out.stderr
        seen.append(json.loads(out.stdout.strip().splitlines()[-1]))
    # the second process loaded the loop the first compiled (or loaded) from numba's cache, and ran the edited
    # kernel: slower, so a different fuel
    assert seen[1]["compiled"] == 0
    assert seen[0]["fuel"] != seen[1]["fuel"]
