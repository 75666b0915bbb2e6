"""Ahead-of-time builds of proxops's numba kernels: the same machine code, loaded without numba.

Importing numba and building its target context costs every process about 0.7-1 s (the
CLI, and each pool worker of a study), more than the trials of a small run. ``proxops
compile`` (`proxops.build`) compiles the kernels `proxops._nb.AOT_KERNELS` names, for the argument
types proxops passes them, into a CPython extension module with numba's own ahead-of-time
compiler (``numba.pycc``), for this machine's CPU as the JIT compiles. A process that finds a
build made for this machine and these sources (`identity`) calls it and never imports numba;
finding and loading it takes a few milliseconds.

- The same bits as the JIT's kernels: the same LLVM code from the same sources (tested on
  both profiles' built-in models).
- Every exported function releases the GIL, so `proxops._fused` spreads a large batch over
  Python threads (numba's own threads need numba).
- A call whose argument types the build lacks goes to numba's JIT (the same bits again).
- A build is keyed on the kernels' source, numba's and llvmlite's versions, the Python ABI
  and the CPU (`identity`); any change makes it stale, and the JIT runs until ``proxops
  compile`` runs again. It lives in numba's cache folder (`proxops._cache.cache_dir`), or in
  ``PROXOPS_AOT_DIR``.
- A build is loaded only after its file's SHA-256 matches the one its manifest records, and only from a
  folder this user owns that no one else may write into (`proxops._cache.unsafe`). A truncated, replaced
  or unreadable build is reported in one line and the JIT runs; ``proxops compile`` builds it again.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import importlib.util
import json
import os
import platform
import sys
from pathlib import Path

import numpy as np

from proxops import _cache

PREFIX = "_proxops_kernels_"
"""The file names of builds start with this (a build's module is ``PREFIX + tag``)."""

_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]


def _file_hash(path: Path | None) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path is not None else "missing"
    except OSError:
        return "missing"


def _package_file(package: str, name: str) -> Path | None:
    """A file of an installed package, found without importing the package."""
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.origin:
        return None
    return Path(spec.origin).parent / name


def _cpu() -> str:
    """The CPU the JIT compiles for: its model and feature flags (Linux), else what `platform` knows."""
    try:
        lines = []
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break
                if line.split(":")[0].strip() in ("vendor_id", "model name", "flags", "Features", "CPU part"):
                    lines.append(line.strip())
        if lines:
            return hashlib.sha256("\n".join(lines).encode()).hexdigest()[:16]
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def _kernel_sources() -> list[Path]:
    """The files the kernels are compiled from (`proxops._nb.SOURCES`, found without importing numba)."""
    from proxops import models

    return [Path(__file__).with_name("_nb.py")] + models.sources()


def identity() -> dict[str, str]:
    """What a build depends on: the kernels' source, numba's and llvmlite's versions, the Python ABI, the CPU."""
    return {
        "kernels": hashlib.sha256("".join(_file_hash(p) for p in _kernel_sources()).encode()).hexdigest()[:16],
        "numba": _file_hash(_package_file("numba", "_version.py")),
        "llvmlite": _file_hash(_package_file("llvmlite", "_version.py")),
        "python": f"{sys.implementation.cache_tag} {_SUFFIX}",
        "cpu": _cpu(),
    }


def _tag(ident: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:16]


def folder() -> Path | None:
    """Where builds live: ``PROXOPS_AOT_DIR``, else numba's cache folder (`proxops._cache.cache_dir`); None if none is usable."""
    if os.environ.get("PROXOPS_AOT_DIR"):
        where = Path(os.environ["PROXOPS_AOT_DIR"])
        why = _cache.unsafe(where)
        if why is not None:
            _cache.refuse(where, why)
            return None
        return where
    try:
        chosen = _cache.cache_dir()
    except OSError:
        return None
    if chosen is not None:
        return chosen
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    return Path(__file__).parent / "__pycache__"


def arg_key(a):
    """The part of numba's type of argument `a` a compiled function is specialised on (None: none the build has)."""
    if isinstance(a, np.ndarray):
        f = a.flags
        if not f.aligned:
            return None
        return ("array", a.dtype.name, a.ndim, "C" if f.c_contiguous else "F" if f.f_contiguous else "A", bool(f.writeable))
    if a is None:
        return "none"
    if isinstance(a, tuple) and hasattr(type(a), "_fields"):  # a record (namedtuple): its fields' keys
        fields = tuple(arg_key(x) for x in a)
        return None if None in fields else ("record", type(a).__name__, fields)
    t = type(a)
    if t is bool or t is np.bool_:
        return "bool"
    if t is int:
        return "int64" if -(2**63) <= a < 2**63 else None
    if t is float:
        return "float64"
    if isinstance(a, np.generic):
        return a.dtype.name
    return None


def _type_key(t):
    """`arg_key` of an argument numba types as `t` (a build exports only signatures this can name)."""
    from numba.core import types

    if isinstance(t, types.Array):
        return ("array", str(t.dtype), t.ndim, t.layout, bool(t.mutable)) if t.aligned else None
    if isinstance(t, types.NoneType):
        return "none"
    if isinstance(t, types.BaseNamedTuple):
        fields = tuple(_type_key(x) for x in t.types)
        return None if None in fields else ("record", t.instance_class.__name__, fields)
    if isinstance(t, types.Boolean):
        return "bool"
    if isinstance(t, (types.Integer, types.Float)):
        return str(t)
    return None


def _freeze(key):
    """A key read back from JSON (lists) as `arg_key` makes it (tuples), at every depth."""
    return tuple(_freeze(k) if isinstance(k, list) else k for k in key)


class Function:
    """A kernel of a build: the exported function for the arguments' types, else numba's JIT kernel (``jit(name)``)."""

    __slots__ = ("name", "_table", "_jit", "_jit_kernel")

    def __init__(self, name: str, table: dict, jit):
        self.name, self._table, self._jit, self._jit_kernel = name, table, jit, None

    def __call__(self, *args):
        f = self._table.get(tuple(map(arg_key, args)))
        if f is None:
            f = self._jit_kernel
            if f is None:
                if self._jit is None:
                    raise RuntimeError(f"the build holds no {self.name} for these argument types, and was loaded "
                                       "without numba's JIT to fall back to")
                f = self._jit_kernel = self._jit(self.name)
        return f(*args)


class Build:
    """A loaded build: `function(name)` for each kernel it holds."""

    def __init__(self, module, exports: list[dict], path: Path, jit):
        self.path, self._jit = path, jit
        self._tables: dict[str, dict] = {}
        for e in exports:
            self._tables.setdefault(e["kernel"], {})[_freeze(e["key"])] = getattr(module, e["export"])

    def __contains__(self, name: str) -> bool:
        return name in self._tables

    def function(self, name: str) -> Function:
        return Function(name, self._tables[name], self._jit)


def _paths(where: Path, tag: str) -> tuple[Path, Path]:
    return where / f"{PREFIX}{tag}{_SUFFIX}", where / f"{PREFIX}{tag}.json"


def load(where: Path | None = None, jit=None) -> Build | None:
    """The build for this machine and these sources in `where` (default `folder()`), or None. `jit(name)`: numba's
    JIT kernel of that name, for calls whose argument types the build lacks (`proxops._jit` passes it)."""
    where = folder() if where is None else where
    if where is None:
        return None
    ident = identity()
    tag = _tag(ident)
    so, manifest = _paths(where, tag)
    try:
        meta = json.loads(manifest.read_text())
    except FileNotFoundError:
        return None  # no build for these sources here
    except (OSError, ValueError) as e:
        return _damaged(manifest, f"its manifest {manifest.name} cannot be read ({e})")
    if not isinstance(meta, dict) or meta.get("identity") != ident:
        return None
    try:
        with open(so, "rb") as f:
            digest = hashlib.file_digest(f, "sha256").hexdigest()
    except OSError as e:
        return _damaged(so, f"it cannot be read ({e.strerror or e})")
    if digest != meta.get("sha256") or not isinstance(meta.get("exports"), list):
        return _damaged(so, "its content does not match the hash its manifest records (truncated, replaced or "
                            "written by an older proxops)")
    name = PREFIX + tag
    try:
        loader = importlib.machinery.ExtensionFileLoader(name, str(so))
        module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(name, so, loader=loader))
        loader.exec_module(module)
        return Build(module, meta["exports"], so, jit)
    except Exception as e:  # noqa: BLE001 - an unusable build: the JIT runs, as without one
        return _damaged(so, f"it cannot be loaded ({type(e).__name__}: {e})")


WARNED = "PROXOPS_AOT_WARNED"
"""Set in the environment once a damaged build was reported, so the processes this one starts do not repeat it."""


def _damaged(path: Path, why: str) -> None:
    """Say once (for this process and those it starts) that the build at `path` is not used, and how to repair it."""
    if not os.environ.get(WARNED):
        os.environ[WARNED] = "1"
        print(f"proxops: the compiled kernel build {path} is not used: {why}; running numba's JIT instead (the same "
              "results). Run `proxops compile` to rebuild it.", file=sys.stderr)
    return None


def remove_superseded(where: Path, ident: dict, tag: str) -> None:
    """Remove the folder's older builds for this Python and CPU (those for another stay: a shared cache folder)."""
    for manifest in where.glob(PREFIX + "*.json"):
        old = manifest.name[len(PREFIX):-len(".json")]
        if old == tag:
            continue
        try:
            theirs = json.loads(manifest.read_text()).get("identity", {})
        except (OSError, ValueError):
            continue
        if theirs.get("python") == ident["python"] and theirs.get("cpu") == ident["cpu"]:
            for f in _paths(where, old):
                with contextlib.suppress(OSError):
                    f.unlink()
