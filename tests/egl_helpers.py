"""One skip rule for the tests that render: no headless EGL context, no camera test."""

import pytest


def renderer_or_skip(sensor=None):
    """`sensor` (default: a plain `CameraSensor`) with its GL renderer made, or skip the test when this machine
    has no headless EGL OpenGL context."""
    if sensor is None:
        from proxops.truth.camera.sensor import CameraSensor

        sensor = CameraSensor()
    try:
        _ = sensor.renderer
    except RuntimeError as exc:
        pytest.skip(f"no headless EGL OpenGL context on this machine: {exc}")
    return sensor
