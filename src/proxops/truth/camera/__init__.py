"""The camera-in-the-loop sensor: render the target, detect its markers, measure the position.

`make_sensor("camera" | "camera-pnp", options)` is the factory the profiles
call; it caches one sensor (and so one GL context) per name and options, so
repeated runs in one process reuse the context and its framebuffers.
"""

from __future__ import annotations

from functools import lru_cache

CAMERA_SENSOR_NAMES = ("camera", "camera-pnp")


@lru_cache(maxsize=8)
def make_sensor(name: str, options=None):
    """The camera sensor called `name` ("camera" or "camera-pnp") with `CameraOptions` (None = defaults)."""
    from proxops.truth.camera.sensor import CameraPnPSensor, CameraSensor

    classes = {"camera": CameraSensor, "camera-pnp": CameraPnPSensor}
    if name not in classes:
        raise KeyError(f"unknown camera sensor {name!r}; available: {', '.join(classes)}")
    return classes[name](options)
