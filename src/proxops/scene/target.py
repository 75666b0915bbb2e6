"""The target spacecraft model: body, reflective docking port plate and five markers (SI metres).

One description is shared by the camera renderer and the 3D viewer. It is a
small JSON file (the default ships as ``proxops/data/target_default.json``);
users bring their own target by writing another file in the same format.

File format (JSON object, all lengths in metres, target body frame = LVLH at
the CW origin, the port facing +x):

    {
      "format": "proxops-target/1",
      "name": "paper-target",
      "materials": {                       # name -> Phong material
        "body":  {"diffuse_rgb": [r, g, b], "specular": 0.3, "shininess": 16},
        ...                                # colours are linear, 0..1
      },
      "boxes": [                           # axis-aligned boxes (body, port plate)
        {"name": "body", "center_m": [x, y, z], "half_size_m": [hx, hy, hz],
         "material": "body"},
        ...
      ],
      "port_m": [0.127, 0.0, 0.0],         # docking port point (port plate face centre)
      "markers": [                         # flat discs facing +x, standing proud of the plate
        {"name": "center", "center_m": [x, y, z], "diameter_m": d,
         "material": "marker_red", "role": "central"},
        {"name": "upper_left", ..., "role": "outer"},   # exactly four "outer" markers
        ...
      ]
    }

Rules checked on load (errors name the field): exactly one ``central`` and four
``outer`` markers, the central one strictly the largest, the outer ones of one
size, every material referenced exists, every size positive. Unknown keys are
errors (a misspelt option silently ignored is a bug factory, STYLE.md 7).

`TargetModel.triangles` turns the description into flat triangle arrays
(positions, normals, material index) that any renderer can upload.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

FORMAT = "proxops-target/1"
"""The ``format`` a target file must declare."""
DEFAULT_MODEL_FILE = "target_default.json"
"""The default model's file name inside the ``proxops.data`` package."""

MARKER_NORMAL_LVLH = np.array([1.0, 0.0, 0.0])
"""Every marker faces +x (the approach axis)."""


@dataclass(frozen=True)
class Material:
    """A Phong material: linear diffuse colour (3,), scalar specular weight and shininess exponent."""

    name: str
    """The name boxes and markers refer to it by."""
    diffuse_rgb: tuple[float, float, float]
    """Linear diffuse colour, each channel in [0, 1]."""
    specular: float
    """Specular weight, 0 to 1."""
    shininess: float
    """Phong shininess exponent."""


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: centre and half sizes (3,) in metres."""

    name: str
    """The box's name (e.g. "body", "port_plate")."""
    center_m: tuple[float, float, float]
    """Centre in the target body frame (LVLH at the CW origin), m."""
    half_size_m: tuple[float, float, float]
    """Half sizes along x, y, z, m."""
    material: str
    """The name of its material."""


@dataclass(frozen=True)
class Marker:
    """A flat circular marker facing +x: centre (3,) m and diameter m."""

    name: str
    """The marker's name."""
    center_m: tuple[float, float, float]
    """Centre in the target body frame, m."""
    diameter_m: float
    """Diameter of the disc, m."""
    material: str
    """The name of its material (its colour is what the detector masks)."""
    role: str  # "central" or "outer"
    """"central" (exactly one) or "outer" (exactly four)."""


@dataclass(frozen=True)
class TargetModel:
    """The validated target description. Build with `load_target` or `TargetModel.from_dict`."""

    name: str
    """The model's name."""
    materials: tuple[Material, ...]
    """Its materials."""
    boxes: tuple[Box, ...]
    """The body and the port plate, as axis-aligned boxes."""
    markers: tuple[Marker, ...]
    """The five markers."""
    port_m: tuple[float, float, float]
    """The docking port point (the port plate's face centre) in the target body frame, m."""

    # ---- derived views used by the renderer and the detector
    # computed once per model (the camera asks for them every frame); the arrays are read-only
    @cached_property
    def central(self) -> Marker:
        """The central marker."""
        return next(m for m in self.markers if m.role == "central")

    @cached_property
    def outer(self) -> tuple[Marker, ...]:
        """The four outer markers, ordered by angle in the (y, z) plane about the central marker."""
        c = np.asarray(self.central.center_m)
        outer = [m for m in self.markers if m.role == "outer"]
        ang = [np.arctan2(m.center_m[2] - c[2], m.center_m[1] - c[1]) for m in outer]
        return tuple(m for _, m in sorted(zip(ang, outer), key=lambda t: t[0]))

    @cached_property
    def marker_centers_m(self) -> np.ndarray:
        """(5, 3) marker centres: central first, then the outer ones in `outer` order (read-only)."""
        centers = np.array([self.central.center_m] + [m.center_m for m in self.outer])
        centers.flags.writeable = False
        return centers

    @cached_property
    def marker_radii_m(self) -> np.ndarray:
        """(5,) marker radii in `marker_centers_m` order, m (read-only)."""
        radii = 0.5 * np.array([self.central.diameter_m] + [m.diameter_m for m in self.outer])
        radii.flags.writeable = False
        return radii

    @property
    def outer_spread_m(self) -> float:
        """RMS distance of the outer markers from their own centroid, in the marker plane (m)."""
        yz = self.marker_centers_m[1:, 1:]
        return float(np.sqrt(np.mean(np.sum((yz - yz.mean(axis=0)) ** 2, axis=1))))

    @property
    def marker_extent_m(self) -> float:
        """Largest distance of any marker edge from the central marker, in the marker plane (m)."""
        c = np.asarray(self.central.center_m)
        return max(float(np.hypot(m.center_m[1] - c[1], m.center_m[2] - c[2])) + 0.5 * m.diameter_m for m in self.markers)

    def material_index(self, name: str) -> int:
        """The index of material `name` in `materials`."""
        return [m.name for m in self.materials].index(name)

    @classmethod
    def from_dict(cls, d: dict, source: str = "<dict>") -> TargetModel:
        """Validate a parsed description (see the module docstring); errors name the field and `source`."""
        return _parse(d, source)

    def to_dict(self) -> dict:
        """The JSON-ready description (round-trips through `from_dict`)."""
        return {
            "format": FORMAT,
            "name": self.name,
            "materials": {
                m.name: {"diffuse_rgb": list(m.diffuse_rgb), "specular": m.specular, "shininess": m.shininess}
                for m in self.materials
            },
            "boxes": [
                {"name": b.name, "center_m": list(b.center_m), "half_size_m": list(b.half_size_m), "material": b.material}
                for b in self.boxes
            ],
            "port_m": list(self.port_m),
            "markers": [
                {"name": m.name, "center_m": list(m.center_m), "diameter_m": m.diameter_m, "material": m.material, "role": m.role}
                for m in self.markers
            ],
        }

    def triangles(self, disc_segments: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Flat triangle soup of the whole model.

        Returns
        -------
        positions_m : (n_tri * 3, 3) float32 vertex positions, target frame (m).
        normals : (n_tri * 3, 3) float32 unit vertex normals.
        material : (n_tri * 3,) int32 index into `materials`.
        """
        pos, nrm, mat = [], [], []
        for b in self.boxes:
            p, n = _box_triangles(np.asarray(b.center_m), np.asarray(b.half_size_m))
            pos.append(p), nrm.append(n), mat.append(np.full(len(p), self.material_index(b.material)))
        for m in self.markers:
            p, n = _disc_triangles(np.asarray(m.center_m), 0.5 * m.diameter_m, disc_segments)
            pos.append(p), nrm.append(n), mat.append(np.full(len(p), self.material_index(m.material)))
        return (
            np.concatenate(pos).astype(np.float32),
            np.concatenate(nrm).astype(np.float32),
            np.concatenate(mat).astype(np.int32),
        )


def load_target(path: str | Path | None = None) -> TargetModel:
    """Load a target description from `path`, or the shipped default when None."""
    if path is None:
        text = resources.files("proxops.data").joinpath(DEFAULT_MODEL_FILE).read_text()
        return _parse(json.loads(text), f"proxops/data/{DEFAULT_MODEL_FILE}")
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise ValueError(f"cannot read target model {path}: {e.strerror or e}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"target model {path} is not valid JSON: {e}") from None
    return _parse(data, str(path))


# ---------------------------------------------------------------- parsing


def _keys(d: dict, where: str, required: set[str], optional: set[str] = frozenset()) -> None:
    if not isinstance(d, dict):
        raise ValueError(f"{where}: expected an object, got {type(d).__name__}")
    missing = required - d.keys()
    unknown = d.keys() - required - optional
    if missing:
        raise ValueError(f"{where}: missing field(s) {sorted(missing)}")
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}")


def _vec(v, where: str, positive: bool = False) -> tuple[float, float, float]:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ValueError(f"{where}: expected 3 finite numbers, got {v!r}")
    if positive and (a <= 0).any():
        raise ValueError(f"{where}: every component must be > 0, got {v!r}")
    return tuple(float(x) for x in a)


def _pos(v, where: str) -> float:
    if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
        raise ValueError(f"{where}: expected a positive number, got {v!r}")
    return float(v)


def _parse(d: dict, source: str) -> TargetModel:
    _keys(d, source, {"format", "name", "materials", "boxes", "port_m", "markers"})
    if d["format"] != FORMAT:
        raise ValueError(f"{source}: format must be {FORMAT!r}, got {d['format']!r}")
    materials = []
    for name, m in d["materials"].items():
        w = f"{source}: materials.{name}"
        _keys(m, w, {"diffuse_rgb", "specular", "shininess"})
        rgb = _vec(m["diffuse_rgb"], f"{w}.diffuse_rgb")
        if not all(0.0 <= c <= 1.0 for c in rgb):
            raise ValueError(f"{w}.diffuse_rgb: components must lie in [0, 1], got {rgb}")
        if not 0.0 <= m["specular"] <= 1.0:
            raise ValueError(f"{w}.specular: must lie in [0, 1], got {m['specular']!r}")
        materials.append(Material(name, rgb, float(m["specular"]), _pos(m["shininess"], f"{w}.shininess")))
    names = {m.name for m in materials}

    def _mat(v, where):
        if v not in names:
            raise ValueError(f"{where}: unknown material {v!r}; defined: {sorted(names)}")
        return v

    boxes = []
    for i, b in enumerate(d["boxes"]):
        w = f"{source}: boxes[{i}]"
        _keys(b, w, {"name", "center_m", "half_size_m", "material"})
        boxes.append(Box(str(b["name"]), _vec(b["center_m"], f"{w}.center_m"),
                         _vec(b["half_size_m"], f"{w}.half_size_m", positive=True), _mat(b["material"], f"{w}.material")))
    markers = []
    for i, m in enumerate(d["markers"]):
        w = f"{source}: markers[{i}]"
        _keys(m, w, {"name", "center_m", "diameter_m", "material", "role"})
        if m["role"] not in ("central", "outer"):
            raise ValueError(f"{w}.role: must be 'central' or 'outer', got {m['role']!r}")
        markers.append(Marker(str(m["name"]), _vec(m["center_m"], f"{w}.center_m"),
                              _pos(m["diameter_m"], f"{w}.diameter_m"), _mat(m["material"], f"{w}.material"), m["role"]))
    central = [m for m in markers if m.role == "central"]
    outer = [m for m in markers if m.role == "outer"]
    if len(central) != 1 or len(outer) != 4:
        raise ValueError(f"{source}: markers must be one 'central' and four 'outer', got {len(central)} and {len(outer)}")
    if len({m.diameter_m for m in outer}) != 1:
        raise ValueError(f"{source}: the four outer markers must share one diameter_m")
    if central[0].diameter_m <= outer[0].diameter_m:
        raise ValueError(f"{source}: the central marker must be larger than the outer ones")
    if len({m.center_m[0] for m in markers}) != 1:
        raise ValueError(f"{source}: all markers must lie in one plane x = const (they face +x)")
    return TargetModel(str(d["name"]), tuple(materials), tuple(boxes), tuple(markers), _vec(d["port_m"], f"{source}: port_m"))


# ---------------------------------------------------------------- meshes


def _box_triangles(c: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """12 triangles of an axis-aligned box, outward normals."""
    pos, nrm = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3)
            n[axis] = sign
            u, v = np.zeros(3), np.zeros(3)
            u[(axis + 1) % 3] = h[(axis + 1) % 3]
            v[(axis + 2) % 3] = h[(axis + 2) % 3]
            f = c + n * h[axis]
            quad = [f - u - v, f + u - v, f + u + v, f - u + v]
            pos += [quad[0], quad[1], quad[2], quad[0], quad[2], quad[3]]
            nrm += [n] * 6
    return np.array(pos), np.array(nrm)


def _disc_triangles(c: np.ndarray, radius_m: float, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """A fan of `segments` triangles: a flat disc in the plane x = c[0], normal +x.

    The polygon's vertices lie on a circle of radius ``radius_m / sqrt(sinc)``
    chosen so the polygon's area equals the circle's (keeps apparent-size
    range estimates unbiased).
    """
    a = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    area_scale = np.sqrt((2.0 * np.pi / segments) / np.sin(2.0 * np.pi / segments))
    r = radius_m * area_scale
    ring = c + r * np.stack([np.zeros_like(a), np.cos(a), np.sin(a)], axis=1)
    pos = np.stack([np.repeat(c[None], segments, 0), ring[:-1], ring[1:]], axis=1).reshape(-1, 3)
    return pos, np.repeat(MARKER_NORMAL_LVLH[None], len(pos), 0)
