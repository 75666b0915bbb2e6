"""Import boundaries: the GNC side never sees the truth side, and the engine never needs the front ends."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "proxops"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    out = set()
    for node in ast.walk(tree):  # function-level imports count too
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_gnc_never_imports_the_truth_side():
    for path in sorted((SRC / "gnc").rglob("*.py")):
        bad = {m for m in _imports(path) if m.startswith(("proxops.truth", "proxops.sim", "proxops.profiles"))}
        assert not bad, f"{path.relative_to(SRC)} imports {bad}"


def test_the_core_never_imports_the_cli_report_or_viewer():
    core = [SRC / "cw.py", SRC / "rng.py", SRC / "profiles.py", SRC / "trajectory.py"] + sorted((SRC / "gym").rglob("*.py"))
    core += sorted((SRC / "sim").rglob("*.py")) + sorted((SRC / "models").rglob("*.py")) + sorted((SRC / "gnc").rglob("*.py")) + sorted((SRC / "truth").rglob("*.py")) + sorted((SRC / "study").rglob("*.py"))
    for path in core:
        bad = {m for m in _imports(path) if m.startswith(("proxops.cli", "proxops.report", "proxops.viewer"))}
        assert not bad, f"{path.relative_to(SRC)} imports {bad}"


def test_the_models_and_the_kernel_layer_import_nothing_above_them():
    # the per-trial models import only each other; the kernel layer (choosing and loading compiled code) only them
    for path in sorted((SRC / "models").rglob("*.py")):
        bad = {m for m in _imports(path) if m.startswith("proxops") and not m.startswith("proxops.models")}
        assert not bad, f"{path.relative_to(SRC)} imports {bad}"
    for name in ("_jit.py", "_aot.py", "_cache.py", "_rows.py", "_nb.py"):
        allowed = ("proxops.models", "proxops._jit", "proxops._aot", "proxops._cache", "proxops._nb")
        bad = {m for m in _imports(SRC / name) if m.startswith("proxops") and not m.startswith(allowed) and m != "proxops"}
        assert not bad, f"{name} imports {bad}"


@pytest.mark.slow
def test_running_trials_loads_no_front_end():
    code = (
        "import sys, numpy as np; from proxops.sim import RunConfig, simulate; import proxops.gym; "
        "simulate(RunConfig(sensor='laser', filter='kalman', max_time_s=5.0), np.array([[2.54, 0.0, 0.0]])); "
        "bad = [m for m in sys.modules if m.startswith(('proxops.cli', 'proxops.report', 'proxops.viewer', 'viser', 'matplotlib'))]; "
        "sys.exit(str(bad) if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr or proc.stdout
