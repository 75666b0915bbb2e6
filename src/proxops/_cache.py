"""The folder numba caches its compilations in (and ``proxops compile`` puts its build in)."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=folder, prefix=".write-test-")
        os.close(fd)
        os.unlink(name)
        return True
    except OSError:
        return False


def cache_dir() -> Path | None:
    """The folder numba should cache in when its own default is not writable; None to keep numba's default.

    numba's default is a ``__pycache__`` beside each source file, then the user's cache
    folder under HOME; for an installed package a non-root user can often write
    neither (and numba then refuses to compile a cached kernel at all). The
    candidates, first writable wins: ``NUMBA_CACHE_DIR`` if set (kept as it is),
    the package's ``__pycache__``, ``$XDG_CACHE_HOME/proxops/numba`` (or
    ``~/.cache/proxops/numba``), ``<tmp>/proxops-numba-<uid>``. Raises OSError when none is.
    An unwritable ``NUMBA_CACHE_DIR`` is passed over for the per-user folders.
    """
    tried = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        if _writable(Path(os.environ["NUMBA_CACHE_DIR"])):
            return None
        tried.append(os.environ["NUMBA_CACHE_DIR"] + " (NUMBA_CACHE_DIR)")
    elif _writable(Path(__file__).parent / "__pycache__"):
        return None
    tried.append(str(Path(__file__).parent / "__pycache__"))
    xdg = os.environ.get("XDG_CACHE_HOME")
    candidates = [Path(xdg) / "proxops" / "numba"] if xdg else []
    try:
        candidates.append(Path.home() / ".cache" / "proxops" / "numba")
    except RuntimeError:  # no home directory
        pass
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    try:
        candidates.append(Path(tempfile.gettempdir()) / f"proxops-numba-{uid}")
    except OSError:  # no usable temporary folder either
        tried.append("the temporary folders")
    for folder in candidates:
        if _writable(folder):
            return folder
        tried.append(str(folder))
    raise OSError("no writable folder for numba's cache (tried " + ", ".join(tried) + ")")
