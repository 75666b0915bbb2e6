"""The camera's stated covariance: a per-axis model of its 1-sigma error against range, fitted to rendered sweeps.

The camera's error is not a known noise added to the truth: it comes out of the
rendering, the image formation and the detection. So the sigma it states with each
measurement is calibrated, not derived: ``proxops camera-errors --fit FILE`` renders the
error sweep (off-axis angles x ranges x noisy frames, the physical profile's image
formation on), takes per axis and range the RMS error (bias and spread folded
together) and fits

    sigma_axis(z) = sqrt(floor_axis^2 + (a_axis * z^b_axis)^2 + (c_axis / z)^2)

(z: range, camera to the marker plane, m) by least squares on the logarithms, so each
range weighs alike from 0.25 m to 14 m: the power law is the far field (the markers
shrink to a few pixels), the 1/z term the near field (a marker hundreds of pixels
across, unevenly lit by the LED, biases its intensity-weighted centroid). The fit shipped with the package is
``proxops/data/camera_covariance.json``; it records the command that regenerates it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

FORMAT = "proxops-camera-covariance/1"
FILE_FORMAT = "proxops-camera-covariances/1"
"""A file: one model per estimator of the centroid pipeline (``models``: "size+offset", "pnp")."""
PACKAGED_FILE = "camera_covariance.json"
ESTIMATORS = ("size+offset", "pnp")
AXES = ("x", "y", "z")
FLOOR_MIN_M = 1e-5
"""The smallest floor a fit may give (10 um): a stated sigma never reaches zero."""


@dataclass(frozen=True)
class CovarianceModel:
    """Per-axis 1-sigma against range: ``sqrt(floor_m^2 + (a z^b)^2 + (c_m2 / z)^2)`` (SI).

    Attributes
    ----------
    a, b, floor_m, c_m2 : (3,) tuples per LVLH axis (x = range, y and z lateral).
    ranges_m, rms_m : the sweep it was fitted to ((k,) and (k, 3), m), kept for the record.
    command, settings : how to regenerate it.
    """

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    floor_m: tuple[float, float, float]
    c_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    ranges_m: tuple[float, ...] = ()
    rms_m: tuple[tuple[float, float, float], ...] = ()
    command: str = ""
    settings: tuple = ()

    def sigma(self, range_m: np.ndarray) -> np.ndarray:
        """(n, 3) stated 1-sigma, m, at ranges (n,) m."""
        z = np.asarray(range_m, float)[:, None]
        far = np.asarray(self.a)[None, :] * z ** np.asarray(self.b)[None, :]
        near = np.asarray(self.c_m2)[None, :] / z
        return np.sqrt(np.asarray(self.floor_m)[None, :] ** 2 + far**2 + near**2)

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "model": "sigma(z) = sqrt(floor_m^2 + (a z^b)^2 + (c_m2 / z)^2), z = range to the marker plane (m), "
                     "per LVLH axis",
            "command": self.command,
            "settings": dict(self.settings),
            "axes": {ax: {"a": self.a[i], "b": self.b[i], "floor_m": self.floor_m[i], "c_m2": self.c_m2[i]}
                     for i, ax in enumerate(AXES)},
            "sweep": {"ranges_m": list(self.ranges_m), "rms_m": [list(r) for r in self.rms_m]},
        }

    @classmethod
    def from_json(cls, d: dict, where: str = "covariance model") -> CovarianceModel:
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise ValueError(f"{where}: not a {FORMAT} file")
        try:
            axes = [d["axes"][ax] for ax in AXES]
            vals = {k: tuple(float(a[k]) for a in axes) for k in ("a", "b", "floor_m", "c_m2")}
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"{where}: axes.x/y/z need numbers a, b, floor_m and c_m2 ({e})") from None
        if not (np.isfinite(list(vals.values())).all() and min(vals["a"]) > 0 and min(vals["floor_m"]) > 0
                and min(vals["c_m2"]) >= 0):
            raise ValueError(f"{where}: a and floor_m must be positive, c_m2 at least 0 and b finite, got {vals}")
        sweep = d.get("sweep", {})
        return cls(vals["a"], vals["b"], vals["floor_m"], vals["c_m2"], tuple(sweep.get("ranges_m", ())),
                   tuple(tuple(r) for r in sweep.get("rms_m", ())), d.get("command", ""),
                   tuple(sorted(d.get("settings", {}).items(), key=lambda kv: kv[0])))


def fit_covariance(ranges_m, rms_m, command: str = "", settings: dict | None = None) -> CovarianceModel:
    """Fit `CovarianceModel` per axis to RMS errors (k, 3) m at ranges (k,) m (NaN or zero entries are skipped).

    Least squares on log sigma over (log a, b, log floor, log c); each axis needs four ranges with an error.
    """
    from scipy.optimize import least_squares

    z = np.asarray(ranges_m, float)
    rms = np.asarray(rms_m, float)
    if rms.shape != (z.size, 3):
        raise ValueError(f"rms_m must have shape ({z.size}, 3), got {rms.shape}")
    a, b, floor, near = [], [], [], []
    for i in range(3):
        ok = np.isfinite(rms[:, i]) & (rms[:, i] > 0)
        if ok.sum() < 4:
            raise ValueError(f"axis {AXES[i]}: errors at {int(ok.sum())} ranges, need at least 4 to fit")
        lz, ly = np.log(z[ok]), np.log(rms[ok, i])
        slope, icpt = np.polyfit(lz, ly, 1)
        lo_floor = np.log(FLOOR_MIN_M)
        x0 = np.array([icpt, slope, max(ly.min() - 1.0, lo_floor + 1e-6), ly.min() - 1.0])

        def resid(p, lz=lz, ly=ly):
            terms = np.stack([np.full_like(lz, 2 * p[2]), 2 * (p[0] + p[1] * lz), 2 * (p[3] - lz)])
            return 0.5 * np.logaddexp.reduce(terms, axis=0) - ly

        sol = least_squares(resid, x0, bounds=([-np.inf, -np.inf, lo_floor, -np.inf], [np.inf] * 4))
        a.append(float(np.exp(sol.x[0])))
        b.append(float(sol.x[1]))
        floor.append(float(np.exp(sol.x[2])))
        near.append(float(np.exp(sol.x[3])))
    return CovarianceModel(tuple(a), tuple(b), tuple(floor), tuple(near), tuple(float(v) for v in z),
                           tuple(tuple(float(v) for v in r) for r in rms), command,
                           tuple(sorted((settings or {}).items())))


def file_json(models: dict[str, CovarianceModel], command: str = "") -> dict:
    """The file's content: {estimator: model}, with the command that regenerates it."""
    return {"format": FILE_FORMAT, "command": command, "models": {k: m.to_json() for k, m in models.items()}}


def _model_of(d: dict, estimator: str, where: str) -> CovarianceModel:
    if not isinstance(d, dict) or d.get("format") != FILE_FORMAT or not isinstance(d.get("models"), dict):
        raise ValueError(f"{where}: not a {FILE_FORMAT} file")
    if estimator not in d["models"]:
        raise ValueError(f"{where}: no model for the {estimator} estimator (has {', '.join(d['models'])})")
    return CovarianceModel.from_json(d["models"][estimator], f"{where}, {estimator}")


def read_covariance(path, estimator: str = "size+offset") -> CovarianceModel:
    """The model of `estimator` in a covariance file (ValueError naming the file if it cannot be used)."""
    p = str(path)
    try:
        with open(p, encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"cannot read the camera covariance file {p!r}: {e}") from None
    return _model_of(d, estimator, p)


@lru_cache(maxsize=4)
def packaged(estimator: str = "size+offset") -> CovarianceModel:
    """The model of `estimator` ("size+offset", "pnp" or "circles") fitted for the package (``proxops/data/camera_covariance.json``)."""
    d = json.loads((resources.files("proxops.data") / PACKAGED_FILE).read_text(encoding="utf-8"))
    return _model_of(d, estimator, PACKAGED_FILE)
