"""The fast renderer: the same scene as `render.Renderer`, cast analytically on the CPU in compiled code.

The target is boxes and flat discs, and the camera's attitude is fixed (looking along -x), so every
surface's image is exact and cheap: a marker disc is an axis-aligned ellipse (drawn as the reference's
64-sided polygon of it), a box's face toward the camera a rectangle, its side faces what the slab test
finds. Each pixel of a window is cast at the
reference renderer's four multisample positions, the surface nearest at each is shaded once per pixel
with the reference's Phong terms (ambient, sun diffuse and Blinn specular, the inspector's LED at the
camera), each sample is quantised to 8 bits and the samples averaged, as the multisample resolve does;
the share of samples on the target is the coverage (0.25 steps). So the images, and what image
formation and detection make of them, are the reference's up to the rasterizer's own rounding at
edges (the agreement is measured: tests/test_camera_fast.py, docs/camera.md).

`FastRenderer` has the reference's `render` and `render_batch`; a batch is cast in one call of the
compiled kernel (`_raster_nb.render_views`) into one buffer, and each view is yielded as its own
arrays. A pixel is computed from its own position alone, so a window's pixels are the full frame's
whatever its size and position. Needs numba (a core dependency), no GL context, no GPU.
"""

from __future__ import annotations

import inspect

import numpy as np

from proxops.scene.target import TargetModel
from proxops.truth.camera.geometry import Intrinsics
from proxops.truth.camera.render import AMBIENT

SAMPLES_4X = np.array([[0.375, 0.125], [0.875, 0.375], [0.125, 0.625], [0.625, 0.875]])
"""The four multisample positions in a pixel (from its top-left corner, px): the standard 4x pattern
Mesa's llvmpipe uses (the reference renderer's)."""

SAMPLES_1X = np.array([[0.5, 0.5]])
"""Without multisampling: the pixel centre."""

REFERENCE_DISC_SEGMENTS = inspect.signature(TargetModel.triangles).parameters["disc_segments"].default
"""The sides of the polygon the reference renderer draws a marker as (`TargetModel.triangles`' default)."""


def _depth_order(discs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The surfaces (kind 0 disc, 1 box; index) nearest the camera first, where each lies wholly in front of
    the next along the optical axis (-x): then a pixel whose footprint the first surface it overlaps holds
    entirely is that surface's alone (`_raster_nb._row_labels`). Empty where they do not (every sample cast)."""
    items = [(d[0], d[0], 0, i) for i, d in enumerate(discs)] + [(b[3], b[0], 1, i) for i, b in enumerate(boxes)]
    items.sort(key=lambda t: -t[0])
    if any(a[1] < b[0] for a, b in zip(items, items[1:])):
        return np.zeros((0, 2), np.int64)
    return np.array([[kind, i] for _, _, kind, i in items], np.int64).reshape(-1, 2)


def _kernel():
    from proxops.truth.camera import _raster_nb

    return _raster_nb.render_views


class FastRenderer:
    """Renders the target seen from the inspector's camera (the arguments of `render.Renderer`).

    `samples`: 0 or 1 = one sample at the pixel centre; more = the 4x pattern (`SAMPLES_4X`; the most
    the reference's llvmpipe gives, so what it renders for any larger request). `disc_segments`: each
    marker is the regular polygon the reference draws (`REFERENCE_DISC_SEGMENTS` sides, a vertex on +y, its
    area the circle's), 0 = the true circle.
    """

    name = "fast (analytic ray caster, CPU)"

    def __init__(
        self,
        model: TargetModel,
        intrinsics: Intrinsics = Intrinsics(),
        sun_dir_lvlh=(0.3, 0.6, 0.75),
        sun_intensity: float = 0.25,
        led_intensity: float = 0.9,
        ambient: float = AMBIENT,
        gain: float = 1.0,
        samples: int = 4,
        disc_segments: int = REFERENCE_DISC_SEGMENTS,
    ):
        if disc_segments != 0 and disc_segments < 3:
            raise ValueError(f"disc_segments must be 0 (true circles) or at least 3, got {disc_segments}")
        self.model = model
        self.k = intrinsics
        self.samples = 0 if samples <= 1 else 4
        self._pattern = SAMPLES_1X if self.samples == 0 else SAMPLES_4X
        names = [m.name for m in model.materials]
        self._mats = np.array([[*m.diffuse_rgb, m.specular, m.shininess] for m in model.materials], np.float64)
        self.disc_segments = int(disc_segments)
        # a disc is the reference's polygon: `disc_segments` sides, its area the circle's (`target._disc_triangles`)
        scale = 1.0 if not disc_segments else np.sqrt((2.0 * np.pi / disc_segments) / np.sin(2.0 * np.pi / disc_segments))
        self._discs = np.array([[*m.center_m, 0.5 * m.diameter_m * scale] for m in model.markers], np.float64)
        self._disc_mat = np.array([names.index(m.material) for m in model.markers], np.int64)
        self._boxes = np.array([[*(np.subtract(b.center_m, b.half_size_m)), *(np.add(b.center_m, b.half_size_m))]
                                for b in model.boxes], np.float64).reshape(-1, 6)
        self._box_mat = np.array([names.index(b.material) for b in model.boxes], np.int64)
        sun = np.asarray(sun_dir_lvlh, float)
        self._light = np.array([*(sun / np.linalg.norm(sun)), sun_intensity, led_intensity, ambient, gain], np.float64)
        self.led_intensity = led_intensity
        self._k = np.array([intrinsics.fx_px, intrinsics.fy_px, intrinsics.cx_px, intrinsics.cy_px, self.disc_segments],
                           np.float64)
        self._order = _depth_order(self._discs, self._boxes)
        # colours of the +x-facing surfaces per material and pixel, filled on first use (`_raster_nb._surface`);
        # calloc'd: only the pages of the windows rendered take memory
        self._table = np.zeros((len(model.materials), intrinsics.height_px, intrinsics.width_px, 7), np.uint8)
        self._render_views = _kernel()

    def render(self, camera_lvlh_m, lights_on: bool, roi: tuple[int, int, int, int] | None = None,
               with_coverage: bool = False):
        """One RGB image of the pixel window `roi` (default: full frame), as `render.Renderer.render`."""
        cam = np.asarray(camera_lvlh_m, float)
        if cam.shape != (3,):
            raise ValueError(f"camera_lvlh_m must have shape (3,), got {cam.shape}")
        window = (0, 0, self.k.width_px, self.k.height_px) if roi is None else tuple(int(v) for v in roi)
        _, on, off, coverage = next(self.render_batch(cam[None], np.array([window])))
        rgb = on if lights_on else off
        return (rgb, coverage) if with_coverage else rgb

    def render_batch(self, camera_lvlh_m, roi):
        """Lights-on image, lights-off image and target coverage of every view, as
        `render.Renderer.render_batch`: yields ``(i, on, off, coverage)`` in input order, (h, w, 3) uint8,
        (h, w, 3) uint8, (h, w) float32. The whole batch is cast in one call before the first yield."""
        cams = np.ascontiguousarray(camera_lvlh_m, np.float64)
        rois = np.ascontiguousarray(roi, np.int64)
        n = cams.shape[0]
        if cams.shape != (n, 3) or rois.shape != (n, 4):
            raise ValueError(f"need (n, 3) positions and (n, 4) windows, got {cams.shape} and {rois.shape}")
        wh = rois[:, 2:].tolist()
        if any(w < 1 or h < 1 or w > self.k.width_px or h > self.k.height_px for w, h in wh):
            raise ValueError("every window must be at least 1 px and at most the full frame")
        offsets = [0]
        for w, h in wh:
            offsets.append(offsets[-1] + w * h)
        total = offsets[-1]
        on, off = np.empty((total, 3), np.uint8), np.empty((total, 3), np.uint8)
        alpha = np.empty(total, np.uint8)
        self._render_views(cams, rois, np.array(offsets[:-1], np.int64), self._k, self._discs, self._disc_mat,
                           self._boxes, self._box_mat, self._mats, self._light, self._pattern, self._order, self._table,
                           on, off, alpha)
        coverage = alpha.astype(np.float32)
        coverage *= np.float32(1.0 / 255.0)
        for i, (w, h) in enumerate(wh):
            a, b = offsets[i], offsets[i + 1]
            yield i, on[a:b].reshape(h, w, 3), off[a:b].reshape(h, w, 3), coverage[a:b].reshape(h, w)

    def release(self) -> None:
        """Nothing to release (no GL objects); the reference renderer's interface."""
