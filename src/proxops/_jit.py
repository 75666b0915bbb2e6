"""Choosing between a compiled kernel and the same code run as plain Python, and loading numba.

Every kernel proxops compiles is made of the per-trial functions of `proxops.models`; where it
does not run compiled, the same functions run as plain Python (`loop`, and each `Kernel`'s plain
implementation), with the same bits, so which one runs is a matter of speed only.
``PROXOPS_NUMBA`` chooses:

- ``0``: always the plain route (numba is never imported);
- ``1``: always the numba kernels (when numba imports);
- unset (``auto``): the plain route for batches smaller than `MIN_BATCH` trials until
  numba is loaded, the numba kernels from then on. numba loads for the first batch of
  `MIN_BATCH` trials or more, or once a process has made `MIN_CALLS` small-batch kernel
  calls. Importing numba and loading its cached compilations costs about 0.4 s once per
  process, which a short one-trial run (``proxops run --trials 1``) would not earn back;
  a long or repeated one (a viewer, a tuner, an environment) does.

numba caches compiled kernels beside the package's sources when that folder is
writable, else in a per-user folder (`proxops._cache.cache_dir`); with no writable folder at
all the plain route runs, with one warning.

Ahead of time: where ``proxops compile`` has built the kernels of `proxops._nb` for this
machine (`proxops._aot`), those kernels (the batched step's loops, the controllers',
coasts, fused trials) run from that build at every batch size, and numba is not imported
for them. ``PROXOPS_AOT=0`` ignores the build.
"""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path

import numpy as np

from proxops._cache import cache_dir

MIN_BATCH = 64
"""In ``auto`` mode, the smallest batch that loads numba."""

MIN_CALLS = 20_000
"""In ``auto`` mode, the small-batch kernel calls after which numba loads (about a second of the plain route)."""

_small_calls = 0

_numba = None
"""The numba module once loaded, False once found unusable, None before the first try."""

_aot_build = None
"""The ahead-of-time build once loaded (`proxops._aot.Build`), False where there is none, None before the first look."""

_kernels: list = []
"""Every `Kernel` made, so that `force_jit` can drop the compiled implementations they hold."""


def mode() -> str:
    """``"0"``, ``"1"`` or ``"auto"`` from ``PROXOPS_NUMBA``."""
    value = os.environ.get("PROXOPS_NUMBA", "auto")
    return value if value in ("0", "1") else "auto"


BLAS_MODULE = "scipy.linalg.cython_blas"
"""The module numba imports, as it registers its implementations, to find a BLAS (`_blas_module_for_numba`)."""


@contextlib.contextmanager
def _blas_module_for_numba():
    """`BLAS_MODULE` in `sys.modules` for the block, imported without running ``scipy.linalg``'s package init.

    As numba registers its array functions (at the first kernel it loads) it checks that a
    BLAS is there with ``import scipy.linalg.cython_blas``, and importing that submodule first
    imports all of ``scipy.linalg`` (0.3-0.4 s here, a third of loading numba), which no proxops
    kernel uses. The extension module itself needs nothing of its package: loaded here, from
    scipy's own file and under its own name, numba's check finds it. After the block it leaves
    `sys.modules` again (unless ``scipy.linalg`` was imported meanwhile), so a later ``import
    scipy.linalg`` (or a kernel of yours that calls BLAS) imports the package as usual, and gets
    this same module object as its ``cython_blas``. Where loading it fails, nothing is left
    behind and numba imports scipy.linalg itself.
    """
    inserted = False
    if BLAS_MODULE not in sys.modules and "scipy.linalg" not in sys.modules:
        import importlib.machinery
        import importlib.util

        try:
            import scipy

            spec = importlib.machinery.PathFinder.find_spec("cython_blas", [str(Path(scipy.__file__).parent / "linalg")])
            if spec is not None and isinstance(spec.loader, importlib.machinery.ExtensionFileLoader):
                loader = importlib.machinery.ExtensionFileLoader(BLAS_MODULE, spec.origin)
                module = importlib.util.module_from_spec(
                    importlib.util.spec_from_file_location(BLAS_MODULE, spec.origin, loader=loader))
                sys.modules[BLAS_MODULE] = module
                inserted = True
                loader.exec_module(module)
                if not getattr(module, "__pyx_capi__", None):
                    raise ImportError(f"{BLAS_MODULE} exports no functions")
        except Exception:  # noqa: BLE001 - any failure: leave the import to numba, as if this had not run
            sys.modules.pop(BLAS_MODULE, None)
            inserted = False
    try:
        yield
    finally:
        if inserted and "scipy.linalg" not in sys.modules:
            sys.modules.pop(BLAS_MODULE, None)


def numba_module():
    """numba, imported with a writable cache folder (`cache_dir`); None when it is missing, disabled or cannot cache."""
    global _numba
    if _numba is None:
        _numba = False
        if mode() != "0":
            try:
                folder = cache_dir()
            except OSError as e:
                print(f"proxops: {e}; running the plain Python route (same results, slower). Set NUMBA_CACHE_DIR "
                      "to a writable folder to use the compiled ones.", file=sys.stderr)
                return None
            if folder is not None:
                os.environ["NUMBA_CACHE_DIR"] = str(folder)
            try:
                with _blas_module_for_numba():
                    import numba
                    from numba.core.registry import cpu_target

                    cpu_target.target_context.refresh()  # numba's implementations, registered now (its BLAS check)
            except ImportError:  # numba missing: the plain route gives the same results, slower
                return None
            if folder is not None:  # numba read its configuration before: make sure it took the folder
                numba.config.CACHE_DIR = str(folder)
            _numba = numba
    return _numba or None


def aot_build():
    """The ahead-of-time build of the kernels for this machine (`proxops._aot.load`), or None (also with
    ``PROXOPS_AOT=0`` or ``PROXOPS_NUMBA=0``)."""
    global _aot_build
    if _aot_build is None:
        _aot_build = False
        if mode() != "0" and os.environ.get("PROXOPS_AOT") != "0":
            from proxops import _aot

            _aot_build = _aot.load(jit=_jit_kernel) or False
    return _aot_build or None


def _jit_kernel(name: str):
    """numba's JIT kernel ``proxops._nb.<name>`` (what a build's function falls back to for arguments it lacks)."""
    numba_module()
    from proxops import _nb

    return getattr(_nb, name)


def compiled(name: str):
    """The compiled kernel ``proxops._nb.<name>``: from the ahead-of-time build where there is one, else numba's JIT."""
    build = aot_build()
    if build is not None and name in build:
        return build.function(name)
    if numba_module() is None:
        raise RuntimeError(f"the compiled kernel {name} needs numba, which cannot run here")
    from proxops import _nb

    return getattr(_nb, name)


def force_jit():
    """Ignore the ahead-of-time build from now on (`proxops.build` warms the JIT up): a token for `restore`."""
    global _aot_build
    saved, _aot_build = _aot_build, False
    for k in _kernels:
        k._numba_impl = None
    return saved


def restore(token) -> None:
    """Undo `force_jit`."""
    global _aot_build
    _aot_build = token
    for k in _kernels:
        k._numba_impl = None


def _use_numpy(n_trials: int) -> bool:
    """The module doc's rule: True where a batch of `n_trials` runs the plain route (counting small calls)."""
    global _small_calls
    m = mode()
    if m == "0":
        return True
    if m == "1" or _numba or n_trials >= MIN_BATCH:
        return False
    _small_calls += 1
    return _small_calls < MIN_CALLS


def wants_numba(n_trials: int) -> bool:
    """True where a batch of `n_trials` runs the compiled kernels (the module doc's rule): always where the
    ahead-of-time build is there, else where the rule picks numba and numba can run."""
    return aot_build() is not None or (not _use_numpy(n_trials) and numba_module() is not None)


def _batch(args) -> int:
    for a in args:
        if isinstance(a, np.ndarray) and a.ndim:
            return a.shape[0]
    return 0


class Kernel:
    """A callable that runs the numba kernel `make_numba_impl()` builds, or its plain implementation (see the module doc).

    ``aot=True``: `make_numba_impl` calls only `compiled` kernels; with the ahead-of-time build
    it runs compiled at every batch size, without importing numba.
    ``eager=True``: a kernel whose plain implementation costs far more than loading numba even for one
    trial (a 6x6 covariance per trial and step); it runs compiled at every batch size wherever numba can."""

    __slots__ = ("plain_impl", "_make", "_numba_impl", "_aot", "_eager")

    def __init__(self, plain_impl, make_numba_impl, aot: bool = False, eager: bool = False):
        self.plain_impl, self._make, self._numba_impl = plain_impl, make_numba_impl, None
        self._aot, self._eager = aot, eager
        _kernels.append(self)

    def _ahead(self) -> bool:
        return self._aot and aot_build() is not None

    def numba_impl(self):
        """The compiled kernel (built on first use), or None where neither the build nor numba can run it."""
        if self._numba_impl is None:
            self._numba_impl = self._make() if self._ahead() or numba_module() is not None else False
        return self._numba_impl or None

    def __call__(self, *args):
        if self._numba_impl:
            return self._numba_impl(*args)
        if mode() == "0" or (not self._eager and not self._ahead() and _use_numpy(_batch(args))):
            return self.plain_impl(*args)
        impl = self.numba_impl()
        return (impl or self.plain_impl)(*args)


def select(plain_impl, make_numba_impl, aot: bool = False, eager: bool = False) -> Kernel:
    """A `Kernel` of `plain_impl` and the numba kernel `make_numba_impl()` builds (importing numba there,
    or taking `compiled` kernels with ``aot=True``)."""
    return Kernel(plain_impl, make_numba_impl, aot, eager)


def loop(name: str, eager: bool = False) -> Kernel:
    """A `Kernel` of the batched step's loop ``proxops.models.batch.<name>``: compiled where numba runs (the
    module doc's rule; `Kernel`'s `eager`), else the same loop as plain Python."""
    from proxops.models import batch

    fn = getattr(batch, name)

    def plain(*args):
        with np.errstate(over="ignore", invalid="ignore"):  # wrapping draws, and overflow as in compiled code
            return fn(*args)

    return select(plain, lambda: compiled(name), aot=True, eager=eager)


def per_trial(n: int, *settings) -> tuple[np.ndarray, ...]:
    """Each model setting as an (n,) float64 array for the batched loops: a per-trial column (`proxops.params`)
    as its values, a single value repeated for every trial (writeable and contiguous either way: one argument
    type for the compiled loops, whichever settings a run disperses)."""
    return tuple(np.full(n, x, np.float64) if np.ndim(x) == 0 else np.ascontiguousarray(np.reshape(x, -1), np.float64)
                 for x in settings)
