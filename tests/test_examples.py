"""The README's controller example really runs and docks."""

import runpy
from pathlib import Path


def test_readme_controller_example(capsys):
    runpy.run_path(str(Path(__file__).parents[1] / "examples" / "my_controller.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "'docked': 50" in out
