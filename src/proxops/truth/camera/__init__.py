"""The camera-in-the-loop sensor: render the target, detect its markers, measure the position.

`make_sensor(name, options, circles)` is the factory the profiles call; it caches
one sensor (and so one GL context) per name and options, so repeated runs in one
process reuse the context and its framebuffers. The pipelines:

- ``camera-centroids``: sub-pixel intensity-weighted centroids, the true intrinsics
  (`proxops.truth.camera.sensor.CameraSensor`);
- ``camera-circles``: the authors' enclosing-circle pipeline with its calibration curve
  (`proxops.truth.camera.circles.CameraCirclesSensor`);
- ``camera-pnp``: the centroids through `cv2.solvePnP`.

The sensor registered as plain ``camera`` is the profile's pipeline (`Profile.camera_pipeline`).
"""

from __future__ import annotations

from functools import lru_cache

CAMERA_SENSOR_NAMES = ("camera-centroids", "camera-circles", "camera-pnp")


@lru_cache(maxsize=8)
def make_sensor(name: str, options=None, circles=None):
    """The camera sensor called `name` (one of `CAMERA_SENSOR_NAMES`) with `CameraOptions` (None = defaults);
    `circles` (`CirclesOptions`) only for ``camera-circles``."""
    from proxops.truth.camera.sensor import CameraPnPSensor, CameraSensor

    if name == "camera-circles":
        from proxops.truth.camera.circles import CameraCirclesSensor

        return CameraCirclesSensor(options, circles)
    classes = {"camera-centroids": CameraSensor, "camera-pnp": CameraPnPSensor}
    if name not in classes:
        raise KeyError(f"unknown camera sensor {name!r}; available: {', '.join(CAMERA_SENSOR_NAMES)}")
    if circles is not None:
        raise ValueError(f"circle pipeline settings given to the {name} sensor")
    return classes[name](options)
