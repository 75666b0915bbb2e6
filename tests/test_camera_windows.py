"""Render windows: a window's pixels are the full frame's, and each marker's own window gives the union's detection.

Why these hold: every window is the full frame's draw with the scissor test
keeping the rasterizer to the window (`proxops.truth.camera.render`), so a pixel
does not depend on the window it is rendered in. The image formation keys each
pixel's noise on its full-frame position and reads the background by position;
only the blur reads neighbours, and a marker window keeps only the pixels at
least the blur's half-size from any edge it does not share with the union
(`marker_windows`). What the union holds outside the marker windows is the
port plate, the body and the background, none of them in a marker's colour.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from egl_helpers import renderer_or_skip
from proxops import profiles
from proxops.rng import Stream, trial_keys
from proxops.truth.camera.circles import CameraCirclesSensor
from proxops.truth.camera.geometry import project
from proxops.truth.camera.optics import (
    Optics,
    draw_noise_seed,
    form_pair,
    glare_saturated,
    lights_off_can_saturate,
    lights_off_max_dn,
)
from proxops.truth.camera.render import lights_off_radiance_max
from proxops.truth.camera.sensor import CameraSensor, marker_windows, plan_views
from proxops.truth.sensors import Dropout

PLANE_X_M = 0.128


@pytest.fixture(scope="module")
def sensor():
    return renderer_or_skip(CameraSensor())


def _poses(n: int, lo_m: float, hi_m: float, seed: int) -> np.ndarray:
    """n camera positions at ranges lo-hi m (geometric), lateral offsets up to ~0.3 and ~0.2 of the range."""
    rng = np.random.default_rng(seed)
    range_m = np.geomspace(lo_m, hi_m, n)
    lateral = rng.uniform(-1.0, 1.0, (n, 2)) * np.array([0.3, 0.2]) * range_m[:, None]
    return np.column_stack([PLANE_X_M + range_m, lateral])


def _same_as(sensor_a, sensor_b, **changes):
    """A copy of `sensor_a` with its options changed, sharing `sensor_b`'s renderer (one GL context)."""
    s = copy.copy(sensor_a)
    s.options = replace(sensor_a.options, **changes)
    s._windows_ok = None
    s._renderer = sensor_b.renderer
    return s


@pytest.fixture(scope="module")
def gl():
    """The reference (moderngl) renderer's sensor: its windows are scissored full-frame draws."""
    return renderer_or_skip(CameraSensor(renderer="moderngl"))


@pytest.mark.slow
@pytest.mark.parametrize("which", ["sensor", "gl"])
def test_every_window_holds_the_full_frames_pixels(which, request):
    """Union windows, marker windows and arbitrary windows: on, off and coverage equal the full frame's, bit for bit.

    (A window drawn through its own sub-frustum at the framebuffer's origin, as before, differed from the full
    frame in ~1 of 10,000 pixel values, by up to 41 levels at edges.) Both renderers."""
    sensor = request.getfixturevalue(which)
    r = _poses(24, 0.3, 14.0, 20261220)
    o = sensor.options
    reason, roi = plan_views(r, sensor.model, sensor.k, sensor.min_range_m, o.max_range_m, o.margin_px)
    assert (reason == Dropout.NONE).sum() >= 20
    rng = np.random.default_rng(7)
    checked_px = 0
    for i in np.flatnonzero(reason == Dropout.NONE):
        full = [a.copy() for a in sensor.render_pair(r[i], with_coverage=True)]
        windows = [roi[i], *marker_windows(r[i], roi[i], sensor.model, sensor.k, o.margin_px, 0)[0],
                   *marker_windows(r[i], roi[i], sensor.model, sensor.k, o.margin_px, 3)[0]]
        c0, r0 = rng.integers(0, 1500), rng.integers(0, 800)
        windows.append((c0, r0, rng.integers(1, 1600 - c0), rng.integers(1, 900 - r0)))  # anywhere, any size
        for c0, r0, w, h in windows:
            got = sensor.render_pair(r[i], (c0, r0, w, h), with_coverage=True)
            for a, b in zip(got, full):
                np.testing.assert_array_equal(a, b[r0:r0 + h, c0:c0 + w])
            checked_px += w * h
    assert checked_px > 2_000_000


def test_marker_windows_keep_each_disc_with_its_margin(sensor):
    """Pure geometry: one window per marker inside the union, the kept part the blur's half-size in from every
    edge not on the union's, holding the marker's disc plus the margin; far off, the union is rendered."""
    o = sensor.options
    k, model = sensor.k, sensor.model
    radii = 0.5 * np.array([model.central.diameter_m] + [m.diameter_m for m in model.outer])
    for pad in (0, 2, 5):
        r = _poses(30, 0.25, 1.5, pad)
        reason, roi = plan_views(r, model, k, sensor.min_range_m, o.max_range_m, o.margin_px)
        assert (reason == Dropout.NONE).sum() >= 25
        for i in np.flatnonzero(reason == Dropout.NONE):
            u0, v0, uw, uh = roi[i]
            win, keep = marker_windows(r[i], roi[i], model, k, o.margin_px, pad)
            assert win.shape == keep.shape == (5, 4)
            assert (win[:, 0] >= u0).all() and (win[:, 1] >= v0).all()
            assert (win[:, 0] + win[:, 2] <= u0 + uw).all() and (win[:, 1] + win[:, 3] <= v0 + uh).all()
            for side in range(2):  # the kept part is pad in from each side not on the union's edge
                lo_w, lo_k = win[:, side], keep[:, side]
                hi_w, hi_k = lo_w + win[:, side + 2], lo_k + keep[:, side + 2]
                np.testing.assert_array_equal(lo_k, np.where(lo_w == roi[i, side], lo_w, lo_w + pad))
                np.testing.assert_array_equal(hi_k, np.where(hi_w == roi[i, side] + roi[i, side + 2], hi_w, hi_w - pad))
            uv = project(model.marker_centers_m, r[i][None], k)[0]
            reach = max(o.margin_px, pad + 2)
            z = r[i, 0] - model.marker_centers_m[0, 0]
            f = np.array([k.fx_px, k.fy_px])
            lo = np.maximum(np.floor(uv - f * radii[:, None] / z - reach), [u0, v0])  # each disc plus the margin,
            hi = np.minimum(np.ceil(uv + f * radii[:, None] / z + reach), [u0 + uw - 1, v0 + uh - 1])  # in the union
            assert (keep[:, :2] <= lo).all() and (keep[:, :2] + keep[:, 2:] - 1 >= hi).all()
    cam = CameraSensor()
    for range_m, windows in ((0.3, True), (8.0, False)):
        r = np.array([PLANE_X_M + range_m, 0.02 * range_m, -0.01 * range_m])
        _, roi = plan_views(r[None], model, k, sensor.min_range_m, o.max_range_m, o.margin_px)
        assert (cam._marker_plan(r, None, roi[0]) is not None) == windows  # far off the union is fewer pixels


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["physical", "paper"])
def test_marker_window_frames_equal_the_unions_where_kept(sensor, profile):
    """Image formation on (noise from one seed, blur, motion blur, the Earth): a marker window's formed frames
    equal the union's formed frames over the kept part, bit for bit."""
    cam = _same_as(profiles.PROFILES[profile].sensor("camera-centroids"), sensor)
    o = cam.options
    r = _poses(8, 0.25, 0.6, 3)
    v = np.array([[-0.02, 0.03, -0.01], [-0.05, -0.04, 0.08]] * 4)  # m/s: up to a few px of motion blur close in
    reason, roi = plan_views(r, cam.model, cam.k, cam.min_range_m, o.max_range_m, o.margin_px)
    used = 0
    for i in np.flatnonzero(reason == Dropout.NONE):
        plan = cam._marker_plan(r[i], v[i], roi[i])
        if plan is None:
            continue
        used += 1
        win, keep, motion = plan
        seed = draw_noise_seed(np.random.default_rng(i))
        c0, r0, w, h = roi[i]
        on, off, cov = cam.render_pair(r[i], roi[i], with_coverage=True)
        u_on, u_off = form_pair(on, off, cov, o.optics, cam.k, (c0, r0), o.sun_dir_lvlh, o.sun_intensity, motion, seed=seed)
        for (wc, wr, ww, wh), (kc, kr, kw, kh) in zip(win, keep):
            on, off, cov = cam.render_pair(r[i], (wc, wr, ww, wh), with_coverage=True)
            w_on, w_off = form_pair(on, off, cov, o.optics, cam.k, (wc, wr), o.sun_dir_lvlh, o.sun_intensity, motion,
                                    seed=seed)
            for a, b in ((w_on, u_on), (w_off, u_off)):
                np.testing.assert_array_equal(a[kr - wr:kr - wr + kh, kc - wc:kc - wc + kw],
                                              b[kr - r0:kr - r0 + kh, kc - c0:kc - c0 + kw])
    assert used >= 6


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["physical", "paper"])
@pytest.mark.parametrize("pipeline", ["camera-centroids", "camera-pnp"])
def test_measures_with_marker_windows_equal_the_unions(sensor, profile, pipeline):
    """Noise on, per-trial streams, velocities: every measured position, validity, reason and sigma agree."""
    base = profiles.PROFILES[profile].sensor(pipeline)
    windows = _same_as(base, sensor)
    union = _same_as(base, sensor, marker_windows=False)
    assert windows.uses_marker_windows and not union.uses_marker_windows
    r = np.concatenate([_poses(20, 0.22, 0.7, 11), _poses(6, 0.7, 6.0, 12)])
    v = np.random.default_rng(5).normal(0.0, 0.03, r.shape)
    stream = Stream(trial_keys(3, np.arange(r.shape[0]))["sensor"])
    for step in (0, 17):
        a = windows.measure(r, v, stream, step)
        b = union.measure(r, v, stream, step)
        assert a.valid.sum() >= 15
        for x, y in ((a.r_lvlh_m, b.r_lvlh_m), (a.valid, b.valid), (a.reason, b.reason), (a.sigma_m, b.sigma_m)):
            np.testing.assert_array_equal(x, y)
    o = windows.options
    reason, roi = plan_views(r, windows.model, windows.k, windows.min_range_m, o.max_range_m, o.margin_px)
    plans = [windows._marker_plan(r[i], v[i], roi[i]) for i in np.flatnonzero(reason == Dropout.NONE)]
    assert sum(p is not None for p in plans) >= 12  # the windows were used, not the union


@pytest.mark.slow
def test_lights_off_bound_holds_and_gates_the_marker_windows(sensor):
    """The bound on a lights-off pixel is at or above every value formed (noise on) and below 255 in both profiles;
    an exposure or glare that could saturate the lights-off frame sends the sensor back to the union (the
    glare test counts saturated pixels over the whole window)."""
    r = _poses(10, 0.3, 12.0, 9)
    for name in ("physical", "paper"):
        cam = _same_as(profiles.PROFILES[name].sensor("camera-centroids"), sensor)
        o = cam.options
        bound = lights_off_max_dn(o.optics, cam.k, lights_off_radiance_max(cam.model, o.sun_intensity), o.sun_dir_lvlh,
                                  o.sun_intensity)
        assert bound < 255 and cam.uses_marker_windows
        reason, roi = plan_views(r, cam.model, cam.k, cam.min_range_m, o.max_range_m, o.margin_px)
        brightest = 0
        for i in np.flatnonzero(reason == Dropout.NONE):
            on, off, cov = cam.render_pair(r[i], with_coverage=True)  # whole frames: the Earth's brightest too
            _, f_off = form_pair(on, off, cov, o.optics, cam.k, (0, 0), o.sun_dir_lvlh, o.sun_intensity,
                                 rng=np.random.default_rng(i))
            brightest = max(brightest, int(f_off.max()))
        assert 0 < brightest <= bound  # sound; loose (the sun's specular peak on the plate is rarely in view)
    phys = profiles.PHYSICAL.sensor("camera").options
    long = replace(phys.optics, exposure_s=0.05)
    into_sun = (-1.0, 0.0, 0.0)  # toward the target, straight down the camera's axis; no Earth to hide it
    glare = replace(phys.optics, background="black")
    kmax = lights_off_radiance_max(sensor.model, phys.sun_intensity)
    assert lights_off_can_saturate(long, sensor.k, kmax, phys.sun_dir_lvlh, phys.sun_intensity)
    assert lights_off_can_saturate(glare, sensor.k, kmax, into_sun, phys.sun_intensity)
    assert not lights_off_can_saturate(Optics(enabled=False), sensor.k, kmax, into_sun, phys.sun_intensity)
    for opts in (replace(phys, optics=long), replace(phys, optics=glare, sun_dir_lvlh=into_sun)):
        cam = CameraSensor(opts)
        assert not cam.uses_marker_windows
    cam = CameraSensor(replace(phys, optics=glare, sun_dir_lvlh=into_sun))
    cam._renderer = sensor.renderer
    reason, roi = plan_views(r[:1], cam.model, cam.k, cam.min_range_m, phys.max_range_m, phys.margin_px)
    on, off, cov = cam.render_pair(r[0], roi[0], with_coverage=True)
    _, f_off = form_pair(on, off, cov, cam.options.optics, cam.k, tuple(roi[0, :2]), into_sun, phys.sun_intensity)
    assert glare_saturated(f_off)  # the bound is not idle: that sun does saturate the frame


@pytest.mark.parametrize("size", [7, 9, 11])
def test_opencvs_blur_is_position_independent_for_the_kernels_windows_use(size):
    """A pixel blurred by `optics.apply_kernel` (OpenCV's filter2D, replicated border) gets the same bits in any
    window holding its kernel's reach: what lets a marker window's kept pixels equal the union's. (Not true of
    3 x 3 and 5 x 5 kernels on OpenCV's vectorised path: `EXACT_BLUR_HALF_PX`.)"""
    from proxops.truth.camera.optics import apply_kernel

    rng = np.random.default_rng(size)
    img = rng.random((900, 1600, 3)).astype(np.float32)
    ker = rng.random((size, size))
    ker /= ker.sum()
    full = apply_kernel(img, ker)
    h = size // 2
    for _ in range(60):
        w, ht = (int(x) for x in rng.integers(size, 300, 2))
        c0, r0 = int(rng.integers(0, 1600 - w)), int(rng.integers(0, 900 - ht))
        part = apply_kernel(np.ascontiguousarray(img[r0:r0 + ht, c0:c0 + w]), ker)
        np.testing.assert_array_equal(part[h:ht - h, h:w - h], full[r0 + h:r0 + ht - h, c0 + h:c0 + w - h])
    cam = profiles.PHYSICAL.sensor("camera")
    r = np.array([PLANE_X_M + 0.35, 0.01, 0.02])
    _, roi = plan_views(r[None], cam.model, cam.k, cam.min_range_m, cam.options.max_range_m, cam.options.margin_px)
    assert cam._marker_plan(r, None, roi[0]) is None  # no velocity: the 5 x 5 PSF alone, the union
    assert cam._marker_plan(r, np.array([-0.02, 0.01, 0.0]), roi[0]) is not None  # with one: 9 x 9, windows


class _Formed(CameraSensor):
    def form_images(self, on, off, coverage, r_lvlh_m, v_lvlh_mps, stream_or_rng, index):
        return super().form_images(on, off, coverage, r_lvlh_m, v_lvlh_mps, stream_or_rng, index)


def test_a_sensor_with_its_own_stages_renders_the_union():
    """`form_images` and `detect_images` are override points: a subclass that overrides either sees the union
    window, as before; turning the option off or rendering full frames does too."""
    assert CameraSensor().uses_marker_windows
    assert not CameraCirclesSensor().uses_marker_windows  # every contour counts in its circle fit
    assert not _Formed().uses_marker_windows
    assert not CameraSensor(marker_windows=False).uses_marker_windows
    assert not CameraSensor(region_only=False).uses_marker_windows
    lens = Optics(enabled=True, distortion=(0.05, 0.0, 0.0, 0.0, 0.0))
    assert not CameraSensor(optics=lens).uses_marker_windows
