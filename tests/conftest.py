import functools
import inspect
import os
import re

import pytest
from hypothesis import settings

# the tests choose between the ahead-of-time kernels and numba's JIT themselves (test_aot.py): a build made by
# `proxops compile` in this checkout must not change which path the other tests take
os.environ.setdefault("PROXOPS_AOT", "0")
# nor may a command under test build the kernels on its own (a minute; `proxops compile` builds them)
os.environ.setdefault("PROXOPS_AUTO_BUILD", "0")
# error paragraphs are wrapped to the terminal: wide enough that no file name under a test's folder (whose path is
# longer under pytest-xdist's workers) is cut inside the name
os.environ.setdefault("COLUMNS", "200")


@pytest.fixture(autouse=True, scope="session")
def _sb3_logs_under_pytests_folder(tmp_path_factory):
    # Stable-Baselines3 makes a log folder for every model it trains ($SB3_LOGDIR, else a new one in the system's
    # temporary folder, left there): the tests' go under pytest's own folder, subprocesses' too
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-logs"))


settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60)
settings.register_profile("dev", deadline=None, max_examples=100)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


# ------------------------------------------------------------------ markers found from what a test does
# `egl`, `browser` and `subprocess` (registered in pyproject.toml) are given by what the test's code, its fixtures'
# code or the module-level helpers it calls use, so a new test is marked without anyone remembering to: `slow` is
# written on the test, from its measured time (CONTRIBUTING.md).
USES = {
    "egl": re.compile(r"\brenderer_or_skip\("),                  # renders with the headless EGL camera
    "browser": re.compile(r"\bplaywright\b"),                    # drives Chromium
    "subprocess": re.compile(r"\bsubprocess\.|\bPopen\("),      # starts another Python (or command)
}


TESTS = os.path.dirname(os.path.abspath(__file__))


@functools.cache
def _source(fn) -> str:
    try:
        return inspect.getsource(fn)
    except (OSError, TypeError):
        return ""


def _code_of(item) -> str:
    fn = getattr(item, "function", None)
    if fn is None:
        return ""
    parts = [_source(fn)]
    module = inspect.getmodule(fn)
    for name in fn.__code__.co_names:  # the module's own helpers the test calls (one level)
        helper = getattr(module, name, None)
        if inspect.isfunction(helper) and inspect.getmodule(helper) is module:
            parts.append(_source(helper))
    for defs in item._fixtureinfo.name2fixturedefs.values():  # every fixture of ours in its closure
        for d in defs:
            if getattr(inspect.getmodule(d.func), "__file__", "").startswith(TESTS):
                parts.append(_source(d.func))
    return "\n".join(parts)


def pytest_collection_modifyitems(config, items):
    for item in items:
        code = _code_of(item)
        for marker, pattern in USES.items():
            if pattern.search(code):
                item.add_marker(getattr(pytest.mark, marker))


# ------------------------------------------------------------------ parallel runs (pytest-xdist's `-n`)
@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config, log):
    """A test file's tests on one worker (`--dist loadfile`) where xdist would spread them (`-n` alone, or
    `--dist load`; another `--dist` is kept): the expensive
    module fixtures (a kernel build, a study folder, a rendered sweep) are then built once, not once per worker."""
    if config.getvalue("dist") == "load":
        from xdist.scheduler import LoadFileScheduling

        return LoadFileScheduling(config, log)
    return None
