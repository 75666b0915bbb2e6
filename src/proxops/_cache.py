"""The folder numba caches its compilations in (and ``proxops compile`` puts its build in)."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

_WARNED: set[str] = set()


def unsafe(folder: Path) -> str | None:
    """Why `folder` must not hold code this process loads (None if it may): another user owns it, or others may
    write into it (group- or world-writable), so a file planted there would run as this user."""
    try:
        st = folder.stat()
    except OSError:
        return None  # not there: created with mode 0700 (or not at all)
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"it is owned by another user (uid {st.st_uid})"
    if st.st_mode & 0o022:
        return f"it is group- or world-writable (mode {st.st_mode & 0o777:o})"
    return None


def refuse(folder: Path, why: str) -> None:
    """Say once per process, on stderr, that `folder` is passed over for compiled code and why."""
    if str(folder) not in _WARNED:
        _WARNED.add(str(folder))
        print(f"proxops: not using {folder} for compiled kernels: {why}, so code planted there would run as you; "
              "make it yours with mode 700 (chmod 700), or set NUMBA_CACHE_DIR to a folder of your own.", file=sys.stderr)


def usable(folder: Path) -> bool:
    """`folder` is safe (`unsafe`; passed over with a message if not) and writable (created with mode 0700)."""
    why = unsafe(folder)
    if why is not None:
        refuse(folder, why)
        return False
    return _writable(folder)


def _writable(folder: Path) -> bool:
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        folder.mkdir(mode=0o700, exist_ok=True)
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
    An unwritable ``NUMBA_CACHE_DIR`` is passed over for the per-user folders. Folders are created
    with mode 0700; one another user owns, or that is group- or world-writable, is passed over
    with a message (`unsafe`): code planted there would run as this user. (The package's own
    ``__pycache__`` is not checked: whoever can write there can already plant the bytecode Python
    runs for proxops itself.)
    """
    tried = []
    if os.environ.get("NUMBA_CACHE_DIR"):
        if usable(Path(os.environ["NUMBA_CACHE_DIR"])):
            return None
        tried.append(os.environ["NUMBA_CACHE_DIR"] + " (NUMBA_CACHE_DIR)")
    elif _writable(Path(__file__).parent / "__pycache__"):  # Python runs the package's bytecode from it anyway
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
        if usable(folder):
            return folder
        tried.append(str(folder))
    raise OSError("no writable folder for numba's cache (tried " + ", ".join(tried) + ")")
