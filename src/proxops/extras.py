"""The optional parts of proxops and the packages each needs (``pip install "proxops[EXTRA]"``).

The core install runs the engine, `proxops run`, studies, the results store, the report and the Gymnasium
environments. A feature whose extra is missing says so, naming the install line (`require`), before it starts.
"""

from __future__ import annotations

import importlib.util

EXTRAS = {
    "camera": ("cv2", "moderngl"),       # the camera sensors: OpenCV (opencv-python-headless) and the headless GL renderer
    "viewer": ("viser",),                # `proxops view`
    "cluster": ("distributed", "dask"),  # studies and tunes on a Dask cluster (--scheduler, --scheduler-file)
    "tune": ("pymoo",),                  # `proxops tune`
    "rl": ("stable_baselines3", "torch"),  # proxops.gym.SB3VecEnv and examples/rl (Stable-Baselines3 on torch)
}
"""Each extra's importable modules (the pyproject's optional dependencies of the same name)."""


class MissingExtra(ImportError):
    """A feature was asked for whose optional dependencies are not installed; the message names the install line."""


def missing(extra: str) -> list[str]:
    """The modules of `extra` that cannot be imported here (found without importing them)."""
    out = []
    for module in EXTRAS[extra]:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            out.append(module)
    return out


def install_line(extra: str) -> str:
    """The command that installs `extra`."""
    return f'pip install "proxops[{extra}]"'


def require(extra: str, what: str) -> None:
    """Raise `MissingExtra` naming `what`, the missing modules and the install line where `extra` is not installed."""
    gone = missing(extra)
    if gone:
        raise MissingExtra(f"{what} needs the {extra} extra, which is not installed here (no module "
                           f"{', '.join(gone)}): {install_line(extra)}")


def camera_sensor(sensor: str) -> bool:
    """Whether the position sensor `sensor` renders camera images (needs the camera extra)."""
    return "camera" in sensor
