"""``proxops compile``: the engine's kernels built ahead of time (`proxops._aot` loads the build).

The build runs every kernel `proxops._nb.AOT_KERNELS` names through numba's JIT with the argument types
proxops passes it (`_warm_up`: real runs of the built-in models), then compiles each signature the JIT
made with numba's ahead-of-time compiler, ``numba.pycc``, into one extension module.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sysconfig
import tempfile
from pathlib import Path

import numpy as np

from proxops import _aot, _jit
from proxops._aot import PREFIX, folder, identity


def _warm_up() -> None:
    """Run every kernel in `AOT_KERNELS` through numba's JIT with the argument types proxops passes it:
    both profiles, the two fused controllers with each built-in sensor and filter, fused and stepped, recorded or
    not, dispersed or not, one trial (whose broadcast arrays are read-only) and many; the other four controllers
    stepped; `proxops.cw.targeting_velocity`; truth beyond CW, fused and stepped; the far-range sensors; and passive
    safety's check."""
    from proxops.sim import RunConfig, simulate

    many = np.tile([[12.70, 1.27, 0.9398], [1.27, 0.127, 0.094]], (_jit.MIN_BATCH // 2, 1))  # far, and near the port
    record = np.zeros(len(many), bool)
    record[0] = True
    dispersed = {"laser_rel_error": np.linspace(0.0, 0.2, len(many))}
    for profile in ("paper", "physical"):
        for arch in ("deliberative", "reactive"):
            for sensor, filt in (("exact", "none"), ("laser", "none"), ("laser", "kalman")):
                cfg = RunConfig(profile=profile, arch=arch, sensor=sensor, filter=filt, max_time_s=60.0)
                for fused in (True, False):
                    simulate(cfg, many, fused=fused, parallel=False)
                    simulate(cfg, many, fused=fused, parallel=False, record=record)
                    simulate(cfg, many[1:2], fused=fused)
                    if sensor == "laser":  # per-trial settings
                        simulate(cfg, many, fused=fused, parallel=False, params=dispersed)
        for arch in ("reactive-axis", "glideslope", "hybrid", "lqr"):  # the step loop's other controllers
            cfg = RunConfig(profile=profile, arch=arch, max_time_s=60.0)
            simulate(cfg, many, fused=False, parallel=False)
            simulate(cfg, many[1:2], fused=False)
    from proxops.cw import targeting_velocity

    targeting_velocity(0.0011, 1.0, many, many[0])
    # truth beyond CW, fused and stepped, its settings shared and per trial, with the CW filter's process noise
    j2_drag = (("truth_model", "j2"), ("atmosphere_density_kg_per_m3", 3e-11))
    for filt in ("kalman", "cw-kalman"):
        cfg = RunConfig(arch="deliberative", sensor="laser", filter=filt, max_time_s=10.0, params=j2_drag)
        for fused in (True, False):
            simulate(cfg, many, fused=fused, parallel=False)
            simulate(cfg, many, fused=fused, parallel=False,
                     params={"chaser_ballistic_m2_per_kg": np.linspace(0.0, 0.02, len(many))})
    # the far-range sensors (the per-step route), with both filters, their settings shared and per trial
    for sensor, filt in (("lidar", "kalman"), ("lidar", "cw-kalman"), ("lidar+laser", "cw-kalman")):
        cfg = RunConfig(arch="lqr", sensor=sensor, filter=filt, max_time_s=10.0)
        simulate(cfg, many, parallel=False)
        simulate(cfg, many, parallel=False, params={"lidar_range_sigma_m": np.linspace(0.005, 0.02, len(many))})
    # passive safety's check on the per-step route, under CW truth and truth beyond CW
    for truth in ((), (("truth_model", "j2"),)):
        cfg = RunConfig(arch="lqr", sensor="laser", max_time_s=10.0, params=(("passive_safety_orbits", 0.1), *truth))
        simulate(cfg, many, fused=False, parallel=False)


def _signatures() -> dict[str, list]:
    """(kernel: [(numba signature, arg keys)]) of the JIT-compiled kernels, after `_warm_up` in this process."""
    from proxops import _nb

    out = {}
    for name in _nb.AOT_KERNELS:
        disp = getattr(_nb, name)
        for args in disp.signatures:
            keys = [_aot._type_key(t) for t in args]
            if None not in keys:
                out.setdefault(name, []).append((disp.overloads[args].signature, keys))
    return out


@contextlib.contextmanager
def _exports_release_gil():
    """numba.pycc's exported wrappers, made to release the GIL around each call as ``nogil=True`` JIT kernels do."""
    from numba.pycc import compiler

    base = compiler.Flags

    class ReleaseGIL(base):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    compiler.Flags = ReleaseGIL
    try:
        yield
    finally:
        compiler.Flags = base


class BuildError(RuntimeError):
    """A build that cannot be made here (no C compiler, an unwritable folder)."""


def missing_tools() -> str | None:
    """Why no build can be made here (no C compiler, no Python headers), None where one can: checked in
    milliseconds, before the minute a build takes."""
    cc = (sysconfig.get_config_var("CC") or "cc").split()
    if not cc or shutil.which(cc[0]) is None:
        return f"no C compiler ({cc[0] if cc else 'cc'}) to link the build with"
    include = sysconfig.get_paths().get("include")
    if not include or not (Path(include) / "Python.h").is_file():
        return "no Python headers (Python.h) to build against"
    return None


LOCK_FILE = ".proxops-build.lock"
"""The lock file, in the build folder, that one building process holds (`ensure`)."""


@contextlib.contextmanager
def _locked(where: Path, waiting):
    """Hold the folder's build lock for the block (an advisory ``flock``: released when the process ends, however
    it ends); `waiting()` is called once if another process holds it. Where there is no ``fcntl`` (Windows) there
    is no lock, and the builds' atomic renames alone keep a reader from a half-written build."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    fd = os.open(where / LOCK_FILE, os.O_CREAT | os.O_RDWR, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            waiting()
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


AUTO_ENV = "PROXOPS_AUTO_BUILD"
"""``PROXOPS_AUTO_BUILD=0``: the commands never build the kernels on their own (`auto_enabled`)."""


def auto_enabled() -> bool:
    """Whether a command that runs many trials builds the kernels itself when there is no current build: not with
    ``PROXOPS_AUTO_BUILD=0``, ``PROXOPS_AOT=0`` (the build is ignored anyway) or ``PROXOPS_NUMBA=0``."""
    return os.environ.get(AUTO_ENV) != "0" and os.environ.get("PROXOPS_AOT") != "0" and _jit.mode() != "0"


def _failed_marker(where: Path) -> Path:
    return where / (PREFIX + _aot._tag(identity()) + ".failed")


def ensure(where: Path | None = None, status=None, waiting=None, force: bool = False, auto: bool = False) -> Path | None:
    """The current build in `where` (default `folder()`), built now if there is none (or with `force`): its path.

    One process builds at a time: others wait on the folder's lock (`waiting()` is told) and then find the build
    it made. With `auto` (a command building on its own) a build that failed here before, for the same sources
    and machine, is not tried again (None; `proxops compile` tries, and says why it fails); a failure
    leaves that mark and raises `BuildError`. `status(text)` is told each stage, as `build` tells it."""
    where = _folder(where)
    with _locked(where, waiting or (lambda: None)):
        current = None if force else _aot.load(where)
        if current is not None:
            return current.path
        marker = _failed_marker(where)
        if auto and marker.exists():
            return None
        try:
            why = missing_tools()
            if why is not None:
                raise BuildError(f"{why}: numba.pycc needs a C compiler (cc) and Python's headers")
            path = build(where, status)
        except BuildError as e:
            if auto:
                with contextlib.suppress(OSError):
                    marker.write_text(str(e) + "\n")
            raise
        marker.unlink(missing_ok=True)
        _jit.restore(None)  # this process loads the new build at its next kernel
        return path


def _folder(where: Path | None) -> Path:
    """The build folder (`where`, default `folder()`), created where missing."""
    where = folder() if where is None else where
    if where is None:
        raise BuildError("no writable folder for the build (set PROXOPS_AOT_DIR)")
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise BuildError(f"cannot create {where}: {e.strerror or e}") from None
    return where


def build(where: Path | None = None, status=None) -> Path:
    """Compile the kernels ahead of time into `where` (default `folder()`): the path of the new build.

    `status(text)` is told each stage. Older builds in the folder for this Python and CPU are removed. Takes about a
    minute (numba compiles each kernel again; a C compiler links the module)."""
    say = status or (lambda text: None)
    where = _folder(where)
    saved, numba_mode = _jit.force_jit(), os.environ.get("PROXOPS_NUMBA")
    os.environ["PROXOPS_NUMBA"] = "1"  # the warm-up's small batches compiled too
    try:
        if _jit.numba_module() is None:
            raise BuildError("numba cannot run here (is it installed?)")
        try:
            from numba.pycc import CC
        except ImportError:  # numba marks numba.pycc as pending deprecation: a later one may not have it
            raise BuildError("this numba has no ahead-of-time compiler (numba.pycc); the kernels run from numba's "
                             "JIT and its cache instead, with the same results") from None

        from proxops import _nb

        say("running the kernels through numba's JIT for their argument types")
        _warm_up()
        signatures = _signatures()
        ident = identity()
        tag = _aot._tag(ident)
        name = PREFIX + tag
        exports = []
        cc = CC(name)
        cc.target_cpu = "host"  # as the JIT compiles (the build is keyed on the CPU)
        cc.verbose = False
        for kernel, sigs in signatures.items():
            for i, (sig, keys) in enumerate(sigs):
                export = f"{kernel}_{i}"
                cc.export(export, sig)(getattr(_nb, kernel).py_func)
                exports.append({"kernel": kernel, "export": export, "key": keys})
        n = len(exports)
        say(f"compiling {n} kernel variants ahead of time (about a minute)")
        with tempfile.TemporaryDirectory(prefix="proxops-aot-", dir=where) as tmp:
            cc.output_dir = tmp
            try:
                with _exports_release_gil():
                    cc.compile()
            except Exception as e:  # noqa: BLE001 - the compiler's or linker's failure, said in one line
                raise BuildError(f"numba.pycc could not build the kernels ({type(e).__name__}: {e}); "
                                 "it needs a C compiler (cc) and Python's headers") from None
            so, manifest = _aot._paths(where, tag)
            os.replace(Path(tmp) / cc.output_file, so)
            part = Path(tmp) / manifest.name
            digest = hashlib.sha256(so.read_bytes()).hexdigest()  # `_aot.load` checks the file against it
            part.write_text(json.dumps({"identity": ident, "sha256": digest, "exports": exports}, indent=1))
            os.replace(part, manifest)  # last: a build without its manifest is never loaded
        _aot.remove_superseded(where, ident, tag)
        return so
    finally:
        _jit.restore(saved)
        if numba_mode is None:
            os.environ.pop("PROXOPS_NUMBA", None)
        else:
            os.environ["PROXOPS_NUMBA"] = numba_mode
