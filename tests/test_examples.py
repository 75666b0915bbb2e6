"""The README's controller example really runs and docks."""

import runpy
from pathlib import Path

import pytest


def test_readme_controller_example(capsys):
    runpy.run_path(str(Path(__file__).parents[1] / "examples" / "my_controller.py"), run_name="__main__")
    out = capsys.readouterr().out
    assert "'docked': 50" in out


@pytest.mark.slow
def test_gym_policy_example_docks_through_the_vector_env():
    # The tutorial's evaluation at small size: the deliberative controller as a policy docks.
    mod = runpy.run_path(str(Path(__file__).parents[1] / "examples" / "gym_policy.py"))
    out = mod["evaluate"](episodes=8, num_envs=8, seed=3)
    assert out["outcome"] == ["docked"] * 8
    assert all(r > 9.0 for r in out["return"])  # docking bonus 10, plus progress, less fuel
