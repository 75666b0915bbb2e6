"""What a resumed study must share with the run that started its folder: the model, the proxops version, the engine.

A study folder records, when it is created, every model and controller parameter its cells run with
(`proxops.study.runner.used_settings`), the proxops version and `engine_digest`, a hash of the source
of every part of proxops that computes a trial. A resume compares the three with this installation
(`changes`) and refuses to pool the missing chunks' trials with the stored ones when any differs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import proxops

_ROOT = Path(proxops.__file__).parent

ENGINE = ("_nb.py", "_fused.py", "_jit.py", "_rows.py", "cw.py", "rng.py", "params.py", "profiles.py", "units.py",
          "trajectory.py", "study/chunk.py", "models/*.py", "sim/*.py", "gnc/*.py", "gnc/controllers/*.py",
          "truth/*.py", "truth/camera/*.py", "scene/*.py", "data/*.json")
"""The files (relative to the package, globs) whose content can change a trial's results: the compiled kernels'
sources (those numba's cache and ``proxops compile`` are stamped with), the engine's Python, the shipped data."""


def engine_files() -> list[Path]:
    """The `ENGINE` files of this installation, in a fixed order."""
    return sorted({p for pattern in ENGINE for p in _ROOT.glob(pattern) if p.is_file()})


def engine_digest() -> str:
    """SHA-256 (16 hex digits) over the names and contents of `engine_files` (read as files: numba is not imported)."""
    h = hashlib.sha256()
    for p in engine_files():
        h.update(p.relative_to(_ROOT).as_posix().encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]


def fingerprint(model: dict) -> dict:
    """What a folder records and a resume compares: proxops's version, `engine_digest` and the model settings."""
    return {"proxops": proxops.__version__, "engine": engine_digest(), "model": json.loads(json.dumps(model, default=str))}


def _diff(old, new, path: str, out: list[str]) -> None:
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new), key=str):
            _diff(old.get(k, "<unset>"), new.get(k, "<unset>"), f"{path}.{k}" if path else str(k), out)
    elif old != new:
        out.append(f"{path}: {json.dumps(old)} then, {json.dumps(new)} now")


def changes(manifest: dict, now: dict, limit: int = 4) -> list[str]:
    """What differs between the run that created the folder (`manifest`) and this one (`now`, a `fingerprint`)."""
    out = []
    then_version = (manifest.get("environment") or {}).get("proxops")
    if then_version != now["proxops"]:
        out.append(f"proxops version: {then_version} then, {now['proxops']} now")
    then_engine = manifest.get("engine")
    if then_engine != now["engine"]:
        out.append("engine code: " + ("not recorded (an older proxops created the folder)" if then_engine is None else
                                      f"digest {then_engine} then, {now['engine']} now"))
    model = []
    _diff(manifest.get("model"), now["model"], "", model)
    if model:
        out.append("model settings: " + "; ".join(model[:limit]) + (f"; and {len(model) - limit} more" if len(model) > limit else ""))
    return out
