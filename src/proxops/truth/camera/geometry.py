"""Pinhole camera geometry: intrinsics from the field of view, the fixed mount, batched projection.

Pixel convention is OpenCV's: pixel ``(col, row)`` has its centre at integer
coordinates, so a 1600 x 900 image has its optical centre at (799.5, 449.5)
and ``cv2.moments`` centroids compare directly with `project`.

The camera is mounted on the inspector with a fixed attitude, looking along
-x (toward the target, whose port faces +x). Camera axes (OpenCV): X right =
LVLH +y, Y down = LVLH -z, Z forward = LVLH -x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

R_CAM_FROM_LVLH = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
"""Rotation taking LVLH components to camera components (rows are the camera axes in LVLH)."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics (pixels). Build with `from_fov` for the paper's lens.

    Attributes
    ----------
    width_px, height_px : image size.
    fx_px, fy_px : focal lengths (non-square pixels allowed).
    cx_px, cy_px : optical centre, OpenCV convention.
    """

    width_px: int = 1600
    height_px: int = 900
    fx_px: float = 800.0 / np.tan(np.radians(48.0))
    fy_px: float = 450.0 / np.tan(np.radians(35.5))
    cx_px: float = 799.5
    cy_px: float = 449.5

    def __post_init__(self):
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(f"image size must be positive, got {self.width_px} x {self.height_px}")
        if not (self.fx_px > 0 and self.fy_px > 0):
            raise ValueError(f"focal lengths must be positive, got fx={self.fx_px}, fy={self.fy_px}")

    @classmethod
    def from_fov(cls, width_px: int = 1600, height_px: int = 900, hfov_deg: float = 96.0, vfov_deg: float = 71.0) -> Intrinsics:
        """Intrinsics of a lens with the given full horizontal and vertical fields of view (the paper's lens: 96 x 71 deg)."""
        if not (0.0 < hfov_deg < 180.0 and 0.0 < vfov_deg < 180.0):
            raise ValueError(f"fields of view must lie in (0, 180) deg, got {hfov_deg} x {vfov_deg}")
        return cls(
            width_px,
            height_px,
            0.5 * width_px / np.tan(np.radians(0.5 * hfov_deg)),
            0.5 * height_px / np.tan(np.radians(0.5 * vfov_deg)),
            0.5 * (width_px - 1),
            0.5 * (height_px - 1),
        )

    @property
    def matrix(self) -> np.ndarray:
        """The (3, 3) camera matrix K."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])


def to_camera(points_lvlh_m: np.ndarray, camera_lvlh_m: np.ndarray) -> np.ndarray:
    """Camera-frame coordinates of points.

    Parameters
    ----------
    points_lvlh_m : (k, 3) points in LVLH (target frame), m.
    camera_lvlh_m : (n, 3) camera positions, m.

    Returns
    -------
    (n, k, 3) camera-frame coordinates, m (Z forward).
    """
    return np.einsum("ij,nkj->nki", R_CAM_FROM_LVLH, points_lvlh_m[None, :, :] - camera_lvlh_m[:, None, :])


def project(points_lvlh_m: np.ndarray, camera_lvlh_m: np.ndarray, k: Intrinsics) -> np.ndarray:
    """Pinhole projection, (n, k, 2) pixel coordinates (col, row); NaN behind the camera."""
    p = to_camera(points_lvlh_m, camera_lvlh_m)
    z = np.where(p[..., 2] > 0, p[..., 2], np.nan)
    return np.stack([k.cx_px + k.fx_px * p[..., 0] / z, k.cy_px + k.fy_px * p[..., 1] / z], axis=-1)


def gl_projection(k: Intrinsics, roi: tuple[int, int, int, int], near_m: float, far_m: float) -> np.ndarray:
    """OpenGL projection (4, 4) of camera-frame points onto the pixel window `roi`.

    ``roi = (col0, row0, width, height)`` in image pixels. The window maps to a
    framebuffer of that size whose row 0 is image row ``row0``, so a readback
    is already top-down and a sub-window renders exactly the pixels of the full
    frame (integer offsets, same sample positions): rendering only the region
    around the port changes no result.
    """
    c0, r0, w, h = roi
    a = (far_m + near_m) / (far_m - near_m)
    b = -2.0 * far_m * near_m / (far_m - near_m)
    return np.array(
        [
            [2.0 * k.fx_px / w, 0.0, 2.0 * (k.cx_px + 0.5 - c0) / w - 1.0, 0.0],
            [0.0, 2.0 * k.fy_px / h, 2.0 * (k.cy_px + 0.5 - r0) / h - 1.0, 0.0],
            [0.0, 0.0, a, b],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
