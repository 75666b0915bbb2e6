"""The fast renderer against the moderngl reference: the same images, the same detections.

Why these hold: both render one scene (the target's boxes and discs, the same lights, the reference's
4x multisample positions, 8-bit samples averaged), so the renders differ only where a multisample
falls between the reference's 64-sided marker polygons and the true circles the fast renderer casts
(within 0.05 px of an edge) and in the rasterizer's rounding. Those few edge pixels move a marker's
intensity-weighted centroid by hundredths of a pixel, an enclosing circle's radius by under a pixel
step, and the PnP pose by far less than its stated sigma; a detection flips only where a marker sits
at a threshold. The poses run from 0.3 m to the camera's maximum range, with the profiles' own image
formation (noise keyed per pixel, so both renderers' frames get the same draws).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from egl_helpers import renderer_or_skip
from proxops import profiles
from proxops.truth.camera.fast import FastRenderer
from proxops.truth.camera.sensor import CameraOptions, CameraPnPSensor, CameraSensor, plan_views
from proxops.truth.measurements import Dropout

N_POSES = 160
MAX_FLIPPED = {"centroids": 0.01, "pnp": 0.01, "circles": 0.04}
"""At most this share of the poses may be detected by one renderer and not the other: the centroid pipeline
weighs every pixel; the circle pipeline, under the paper profile's heavy image noise (fitted to the
authors' log), fails on about a third of the frames closer than 0.7 m, and at that margin a one-level
difference in a few edge pixels decides some of them."""


def _poses(sensor, n: int, seed: int = 2812) -> np.ndarray:
    """Seeded camera positions whose five markers are in view, range log-uniform from 0.3 m to the maximum."""
    rng = np.random.default_rng(seed)
    o, k = sensor.options, sensor.k
    out = []
    while len(out) < n:
        range_m = float(np.exp(rng.uniform(np.log(0.3), np.log(o.max_range_m))))
        half_w, half_h = range_m * k.cx_px / k.fx_px, range_m * k.cy_px / k.fy_px
        r = np.array([0.128 + range_m, rng.uniform(-0.8, 0.8) * half_w, rng.uniform(-0.8, 0.8) * half_h])
        reason, _ = plan_views(r[None], sensor.model, k, sensor.min_range_m, o.max_range_m, o.margin_px)
        if reason[0] == Dropout.NONE:
            out.append(r)
    return np.array(out)


def _with_renderer(sensor, renderer: str):
    s = type(sensor).__new__(type(sensor))
    s.__dict__.update(sensor.__getstate__())
    s.options = replace(sensor.options, renderer=renderer)
    s._renderer = None
    return s


@pytest.fixture(scope="module")
def runs():
    """Per pipeline: the poses and each renderer's detections (and estimates) of them. camera-pnp detects
    as camera-centroids does (the same options, renders and detector): its estimates come from those."""
    out = {}
    ctx = None
    for name, profile, pipeline in (("centroids", "physical", "camera-centroids"), ("circles", "paper", "camera-circles")):
        base = profiles.get(profile).sensor(pipeline)
        poses = _poses(base, N_POSES)
        fast, ref = _with_renderer(base, "fast"), _with_renderer(base, "moderngl")
        if ctx is None:
            ctx = renderer_or_skip(ref).renderer
        else:
            ref._renderer = ctx
        res = {"poses": poses, "sensor": fast}
        for label, s in (("fast", fast), ("ref", ref)):
            res[label] = [s.detect(r, None, np.random.default_rng(i)) for i, r in enumerate(poses)]
        out[name] = res
    pnp = CameraPnPSensor(out["centroids"]["sensor"].options)
    out["pnp"] = dict(out["centroids"], sensor=pnp)
    for res in out.values():
        for label in ("fast", "ref"):
            res[label + "_est"] = np.array([res["sensor"].estimate(d) if d.reason == Dropout.NONE else np.full(3, np.nan)
                                            for d in res[label]])
    return out


def _both(res) -> np.ndarray:
    return np.array([a.reason == Dropout.NONE and b.reason == Dropout.NONE for a, b in zip(res["fast"], res["ref"])])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["centroids", "pnp", "circles"])
def test_same_detections(runs, name):
    res = runs[name]
    found_f = np.array([d.reason == Dropout.NONE for d in res["fast"]])
    found_r = np.array([d.reason == Dropout.NONE for d in res["ref"]])
    assert found_r.mean() > (0.6 if name == "circles" else 0.95)  # the poses are ones the camera sees
    assert np.mean(found_f != found_r) <= MAX_FLIPPED[name]


@pytest.mark.slow
def test_blob_centroids_agree_to_five_hundredths_of_a_pixel(runs):
    res = runs["centroids"]
    both = _both(res)
    d = np.concatenate([a.centroids_px - b.centroids_px for a, b, ok in zip(res["fast"], res["ref"], both) if ok])
    assert np.sqrt(np.mean(np.sum(d**2, axis=1))) <= 0.05


def test_circle_centres_agree_to_a_tenth_of_a_pixel(runs):
    """The circle pipeline's centres come from whole-pixel contours (a pixel more or less moves one by up to
    half a pixel): the same markers, within 0.1 px RMS. Its outer four are listed by radius, so they are
    matched by position."""
    res = runs["circles"]
    both = _both(res)
    d = []
    for a, b, ok in zip(res["fast"], res["ref"], both):
        if ok:
            d.append(np.linalg.norm(a.centroids_px[0] - b.centroids_px[0]))
            d.extend(np.linalg.norm(a.centroids_px[1:, None] - b.centroids_px[None, 1:], axis=2).min(axis=1))
    d = np.array(d)
    assert d.max() < 1.5  # the same markers
    assert np.sqrt(np.mean(d**2)) <= 0.1


def test_circle_radii_agree_within_half_a_pixel(runs):
    res = runs["circles"]
    both = _both(res)
    d = np.concatenate([a.radii_px - b.radii_px for a, b, ok in zip(res["fast"], res["ref"], both) if ok])
    assert np.max(np.abs(d)) <= 0.5


def test_pnp_pose_within_its_stated_sigma(runs):
    res = runs["pnp"]
    both = _both(res)
    sensor = res["sensor"]
    est_f, est_r = res["fast_est"][both], res["ref_est"][both]
    sigma = sensor._sigma(est_r)
    assert np.all(np.abs(est_f - est_r) <= sigma)


@pytest.mark.slow
def test_fast_renders_the_reference_pixels_but_at_marker_edges():
    """Full frames close in and far out: every pixel's coverage is the reference's, and colours differ by
    more than one level (the rounding of the shading) only at a few marker-edge pixels (a sample within
    the rasterizer's fixed-point snap of an edge)."""
    sensor = renderer_or_skip(CameraSensor(renderer="moderngl"))
    ref = sensor.renderer
    fast = FastRenderer(sensor.model, sensor.k)
    for r in ([0.128 + 0.4, 0.03, -0.02], [0.128 + 2.5, 0.2, 0.1], [0.128 + 12.0, 1.2, -0.9]):
        full = np.array([[0, 0, sensor.k.width_px, sensor.k.height_px]])
        _, on_r, off_r, cov_r = next(ref.render_batch(np.array([r]), full))
        _, on_f, off_f, cov_f = next(fast.render_batch(np.array([r]), full))
        assert np.array_equal(cov_f, cov_r)
        on_target = cov_r > 0
        for f, g in ((on_f, on_r), (off_f, off_r)):
            level = np.abs(f.astype(int) - g).max(axis=2)
            assert level.max() <= 1 or np.sum(level > 1) <= 0.001 * on_target.sum() + 5


def test_a_window_is_the_full_frames_pixels():
    fast = FastRenderer(CameraSensor().model)
    r = np.array([0.128 + 0.7, 0.02, 0.01])
    _, on, off, cov = next(fast.render_batch(r[None], np.array([[0, 0, 1600, 900]])))
    _, on_w, off_w, cov_w = next(fast.render_batch(r[None], np.array([[700, 300, 123, 97]])))
    assert np.array_equal(on_w, on[300:397, 700:823]) and np.array_equal(off_w, off[300:397, 700:823])
    assert np.array_equal(cov_w, cov[300:397, 700:823])


def test_the_per_row_shortcuts_give_the_pixels_every_sample_cast_gives():
    """The renderer decides per row which columns one surface wholly holds (shaded once, from the table of
    front colours once filled) and which it cannot touch: every pixel must be what casting each of its four
    samples gives (an empty depth order casts them all). Poses close in, far out, off to the side (box side
    faces), just in front of the markers and between the marker plane and the plate; windows across the
    markers' edges, and whole frames."""
    fast = FastRenderer(CameraSensor().model)
    cast = FastRenderer(fast.model)
    cast._order = np.zeros((0, 2), np.int64)
    rng = np.random.default_rng(2899)
    rng_m = np.exp(rng.uniform(np.log(0.02), np.log(15.0), 40))
    cams = np.stack([0.128 + rng_m, rng.normal(0.0, 0.25, 40) * rng_m, rng.normal(0.0, 0.2, 40) * rng_m], axis=1)
    cams = np.vstack([cams, [[0.1300, 0.0, 0.0], [0.12775, 0.01, -0.02], [0.6, 0.35, 0.1], [0.3, -0.05, 0.25]]])
    c0 = rng.integers(0, 1500, len(cams))
    r0 = rng.integers(0, 800, len(cams))
    rois = np.stack([c0, r0, rng.integers(1, 1600 - c0 + 1), rng.integers(1, 900 - r0 + 1)], axis=1)
    rois[-4:] = [0, 0, 1600, 900]
    for _ in range(2):  # the second time from the filled table of front colours
        for (_, on, off, cov), (_, on_c, off_c, cov_c) in zip(fast.render_batch(cams, rois), cast.render_batch(cams, rois)):
            assert np.array_equal(on, on_c) and np.array_equal(off, off_c) and np.array_equal(cov, cov_c)


def test_unknown_renderer_is_refused():
    with pytest.raises(ValueError, match="renderer"):
        CameraOptions(renderer="vulkan")


def test_the_renderer_is_a_model_parameter():
    assert type(profiles.PAPER.sensor("camera").renderer) is FastRenderer  # the default, in both profiles
    cam = profiles.PAPER.with_params({"camera_renderer": "moderngl"}).sensor("camera")
    assert cam.options.renderer == "moderngl" and cam.circles.fallback  # the profile's other settings kept
    with pytest.raises(ValueError, match="renderer"):
        profiles.PHYSICAL.with_params({"camera_renderer": "opengl"})
