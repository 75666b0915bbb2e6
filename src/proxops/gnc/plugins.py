"""Controllers from a user's Python file: ``proxops run --controller FILE`` and a study's ``plugin = "FILE"``.

A plugin file is an ordinary module that registers one or more controllers
with ``@proxops.gnc.controllers.register("name", params=...)``. It is imported
once per process under a private module name; a later file may register a
name an earlier file did (the built-ins' names are taken). Study workers receive the file's
text with each chunk, so a cluster's workers need only proxops (and whatever the
plugin itself imports), not the file at the same path.
"""

from __future__ import annotations

import ast
import hashlib
import linecache
import sys
import traceback
import types
from pathlib import Path

from proxops.gnc import controllers


class PluginError(ValueError):
    """A plugin file that cannot be read or imported; the message names the file."""


_LOADED: dict[str, tuple[str, list[str]]] = {}
"""Absolute path -> (sha256 of the text loaded, controller names it registered)."""


def read(path: str | Path) -> str:
    """The plugin file's text (PluginError naming it if it cannot be read)."""
    path = Path(path)
    if path.suffix != ".py":
        raise PluginError(f"plugin {path} is not a Python file (*.py)")
    try:
        return path.read_text(encoding="utf-8")
    except OSError as e:
        raise PluginError(f"cannot read plugin {path}: {e.strerror or e}") from None
    except UnicodeDecodeError:
        raise PluginError(f"plugin {path} is not UTF-8 text") from None


def own_interrupt(e: KeyboardInterrupt, file: str | None) -> bool:
    """A KeyboardInterrupt a plugin raised itself (its innermost frame a ``raise`` in its own file), not Ctrl-C."""
    tb = e.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    if tb is None or file is None or tb.tb_frame.f_code.co_filename != file:
        return False
    return linecache.getline(file, tb.tb_lineno).lstrip().startswith("raise")


def _imported(tree: ast.AST, here: Path) -> list[tuple[Path, str]]:
    """(folder, dotted module name) of every module an import statement in `tree` (a file in `here`) may load."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(None, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = None
            if node.level:  # relative: from the importing file's folder, up level - 1
                base = here
                for _ in range(node.level - 1):
                    base = base.parent
            mod = node.module or ""
            out += [(base, mod)] if mod else []
            out += [(base, f"{mod}.{a.name}" if mod else a.name) for a in node.names if a.name != "*"]
    return out


def local_modules(path: str | Path) -> list[Path]:
    """The Python files next to or below the plugin `path` that it imports, and those import in turn (sorted).

    A study's digest holds their hashes beside the plugin's own, so a changed helper module is a
    different study: its folder is not resumed with them.
    """
    plugin = Path(path).resolve()
    root = plugin.parent
    seen: set[Path] = set()
    todo = [plugin]
    while todo:
        f = todo.pop()
        try:
            tree = ast.parse(f.read_bytes(), str(f))
        except (OSError, SyntaxError, ValueError):
            continue
        for base, name in _imported(tree, f.parent):
            parts = name.split(".")
            stems = [(root if base is None else base) / Path(*parts[:i]) for i in range(1, len(parts) + 1)]  # a.b: a too
            for cand in [c for stem in stems for c in (stem.with_suffix(".py"), stem / "__init__.py")]:
                if cand.is_file() and cand.resolve().is_relative_to(root) and cand.resolve() not in seen | {plugin}:
                    seen.add(cand.resolve())
                    todo.append(cand.resolve())
    return sorted(seen)


def load(path: str | Path, source: str | None = None) -> list[str]:
    """Import the plugin at `path` (or its text `source`) once; returns the controller names it registered.

    Without `source`, a path already loaded in this process is not read again.
    """
    key = str(Path(path).resolve())
    if source is None and key in _LOADED:
        return _LOADED[key][1]
    text = read(key) if source is None else source
    sha = hashlib.sha256(text.encode()).hexdigest()
    if key in _LOADED:
        if _LOADED[key][0] == sha:
            return _LOADED[key][1]
        for name in _LOADED[key][1]:  # the file changed: its new text replaces its controllers
            controllers.unregister(name)
    before = dict(controllers._REGISTRY)
    mod = types.ModuleType(f"proxops_plugin_{sha[:12]}")
    mod.__file__ = key
    sys.modules[mod.__name__] = mod  # dataclasses and pydantic resolve annotations through it
    from proxops.study import watchdog

    limit, ours = watchdog.DEFAULT_S, False
    try:
        with watchdog.watch(f"plugin {key}'s import", limit) as beat:
            ours = beat is not watchdog.unwatched  # not within a chunk's own watch
            exec(compile(text, key, "exec"), mod.__dict__)  # noqa: S102 - running the user's own file is the point
    except (Exception, SystemExit, KeyboardInterrupt, watchdog.ChunkStalled) as e:  # a plugin's sys.exit() must not end proxops
        if (isinstance(e, KeyboardInterrupt) and not own_interrupt(e, key)) or (isinstance(e, watchdog.ChunkStalled)
                                                                                and not ours):
            raise  # Ctrl-C while it imported, or the chunk's watchdog: theirs to report
        sys.modules.pop(mod.__name__, None)
        _LOADED.pop(key, None)
        for name in set(controllers._REGISTRY) - set(before):
            controllers.unregister(name)
        frames = [f for f in traceback.extract_tb(e.__traceback__) if f.filename == key]
        where = f" (line {frames[-1].lineno})" if frames else ""
        if isinstance(e, watchdog.ChunkStalled):
            raise PluginError(f"plugin {key} did not finish importing within {limit:g} s{where}; it hangs") from None
        raise PluginError(f"plugin {key} failed to import{where}: {type(e).__name__}: {e}") from None
    names = sorted(n for n, f in controllers._REGISTRY.items() if before.get(n) is not f)
    if not names:
        raise PluginError(f"plugin {key} registers no controller; decorate a factory with "
                          "@proxops.gnc.controllers.register(\"name\")")
    for other, (_, other_names) in list(_LOADED.items()):  # a file whose names this one took over loads again when asked
        if set(other_names) & set(names):
            del _LOADED[other]
    controllers._FROM_FILES.update(names)
    _LOADED[key] = (sha, names)
    return names
