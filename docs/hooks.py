"""MkDocs hooks: the parts of the site that are computed while it builds, so they cannot drift.

- ``reference/cli.md`` is written from the `proxops` command tree itself
  (`typer.main.get_command`): every command, argument and option with its type,
  default, limits and help.
- The tutorials in ``examples/tutorials/`` are run at a small size; their figures
  become ``tutorials/figures/*.png`` and what they print replaces the
  ``<!-- output: NAME -->`` markers of the tutorial pages.

With ``PROXOPS_DOCS_RUNS=FOLDER`` the tutorials run into ``FOLDER/NAME/`` and stay
there, each with ``result.pickle`` (what it printed and returned), so that the tests of
the built site check the very runs the site shows instead of running them again.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import pickle
import re
import runpy
import shutil
import tempfile
from enum import Enum
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = ROOT / "examples" / "tutorials"
log = logging.getLogger("mkdocs.hooks.proxops")

# name -> (script, keyword arguments of its `tutorial(out_dir, **kw)`): small sizes, so the site builds in about a minute
RUNS = {
    "controller-study": ("controller_study.py", {"states": 8}),
    "gym-policy": ("gym_policy_eval.py", {"episodes": 16, "num_envs": 16}),
    "camera": ("camera_trial.py", {"sweep_ranges_m": (0.5, 1.0, 2.5, 5.0, 7.6, 12.7)}),
}

RUNS_ENV = "PROXOPS_DOCS_RUNS"
RESULT_FILE = "result.pickle"

_outputs: dict[str, str] = {}
_tmp: tempfile.TemporaryDirectory | None = None


# ------------------------------------------------------------------ CLI reference
def _type_text(p) -> str:
    """The option's type in words, from its click parameter type (what the command line accepts)."""
    if getattr(p, "is_flag", False):
        return "flag"
    t = p.type
    choices = getattr(t, "choices", None)
    if choices:
        return "one of " + ", ".join(f"`{getattr(c, 'value', c)}`" for c in choices)
    name = getattr(t, "name", str(t))
    words = {"integer": "integer", "int": "integer", "integer range": "integer", "int range": "integer",
             "float": "number", "float range": "number", "text": "text", "str": "text", "path": "path",
             "boolean": "flag", "bool": "flag"}
    return words.get(name, name)


def _default_text(p) -> str:
    if p.required:
        return "required"
    d = p.default
    if getattr(p, "is_flag", False):
        if p.secondary_opts:
            return f"`{p.opts[0] if d else p.secondary_opts[0]}`"
        return "off" if not d else "on"
    if d is None or d == []:
        # no value of its own: the command picks one when the option is left out, as its help says ("X (default)",
        # "(default: X)"); never "none", which reads as the `none` controller or filter
        said = re.search(r"(\w[\w-]*) \(default\)|\(default:? ([^)]+)\)", p.help or "")
        return _cell(next(g for g in said.groups() if g)) if said else "not set"
    if isinstance(d, Enum):
        d = d.value
    if isinstance(d, (list, tuple)):
        return ", ".join(f"`{x}`" for x in d)
    return f"`{d}`"


def _limits(p) -> tuple:
    """The option's (min, max), each None where unbounded: on the option or on its click range type."""
    return tuple(getattr(p, k, None) if getattr(p, k, None) is not None else getattr(p.type, k, None)
                 for k in ("min", "max"))


def _limits_text(p) -> str:
    lo, hi = _limits(p)
    if lo is None and hi is None:
        return ""
    if lo is not None and hi is not None:
        return f"{lo:,} to {hi:,}"
    return f"at least {lo:,}" if lo is not None else f"at most {hi:,}"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def cli_reference() -> str:
    """The command-line reference page (Markdown), from the commands themselves."""
    import typer

    from proxops.cli import app

    group = typer.main.get_command(app)
    lines = [
        "# Command line",
        "",
        "Every `proxops` command with each of its arguments and options: type, default, limits and meaning. "
        "This page is generated from the commands themselves when the site is built; `proxops COMMAND --help` "
        "prints the same. Bad input exits with status 2 and a message naming the option.",
        "",
    ]
    for name, cmd in group.commands.items():
        lines += [f"## `proxops {name}`", "", _cell(cmd.help or ""), ""]
        args = [p for p in cmd.params if p.param_type_name == "argument"]
        opts = [p for p in cmd.params if p.param_type_name == "option"]
        usage = " ".join([f"proxops {name}", *(p.name.upper() if p.required else f"[{p.name.upper()}]" for p in args), "[OPTIONS]"])
        lines += ["```", usage, "```", ""]
        lines += ["| argument or option | type | default | limits | meaning |", "|---|---|---|---|---|"]
        for p in args + opts:
            names = p.name.upper() if p.param_type_name == "argument" else " / ".join(f"`{o}`" for o in [*p.opts, *p.secondary_opts])
            if p.multiple:
                names += " (repeatable)"
            lines.append(f"| {names} | {_cell(_type_text(p))} | {_default_text(p)} | {_limits_text(p)} | {_cell(p.help or '')} |")
        lines.append("")
    return "\n".join(lines)


# ------------------------------------------------------------------ tutorials
def run_tutorial(name: str, out_dir: Path) -> tuple[str, dict]:
    """Run tutorial `name` at its small size into `out_dir`: (what it printed, what its `tutorial` returned)."""
    script, kw = RUNS[name]
    mod = runpy.run_path(str(TUTORIALS / script), run_name=f"proxops_tutorial_{name.replace('-', '_')}")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        result = mod["tutorial"](out_dir, **kw)
    return buf.getvalue(), result


def on_files(files, config):
    global _tmp
    files.append(File.generated(config, "reference/cli.md", content=cli_reference()))
    keep = os.environ.get(RUNS_ENV)
    if keep:
        base = Path(keep).resolve()
    else:
        _tmp = tempfile.TemporaryDirectory(prefix="proxops-docs-")
        base = Path(_tmp.name)
    os.environ.setdefault("MPLBACKEND", "Agg")
    for name in RUNS:
        log.info("running tutorial %s", name)
        out_dir = base / name
        shutil.rmtree(out_dir, ignore_errors=True)  # a kept folder of an earlier build: the study would resume from it
        try:
            out, result = run_tutorial(name, out_dir)
        except Exception as e:  # the site shows what the tutorials do: one that fails stops the build
            raise PluginError(f"tutorial {name} (examples/tutorials/{RUNS[name][0]}) failed: {type(e).__name__}: {e}") from e
        if keep:
            (out_dir / RESULT_FILE).write_bytes(pickle.dumps({"printed": out, "result": result}))
        _outputs[name] = out
        for fig, path in result["figures"].items():
            files.append(File.generated(config, f"tutorials/figures/{name}-{fig}.png", abs_src_path=str(path)))
    return files


def on_page_markdown(markdown, page, config, files):
    for name, out in _outputs.items():
        marker = f"<!-- output: {name} -->"
        if marker in markdown:
            markdown = markdown.replace(marker, "```text\n" + out.rstrip() + "\n```")
    return markdown


def on_post_build(config):
    global _tmp
    if _tmp is not None:
        _tmp.cleanup()
        _tmp = None
