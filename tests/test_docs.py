"""The documentation site: its tutorials run and say what they show, its recipes run, its CLI reference is
the commands', every public name in its API reference has a summary, and the built site opens in Chromium.

The site is built once per CI run: `.ci/run` builds it (`mkdocs build --strict`, with ``PROXOPS_DOCS_RUNS`` keeping
the tutorials' runs) before the tests, and these tests read that build when it is newer than every file it is made
from (``PROXOPS_SITE_DIR`` names another build); otherwise they build the site themselves. The tutorial tests check
the runs the site shows where that build kept them, so each tutorial runs once.
"""

import functools
import http.server
import json
import os
import pickle
import re
import runpy
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from browser_helpers import CHROMIUM
from egl_helpers import renderer_or_skip

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs"
TUTORIALS = ROOT / "examples" / "tutorials"


SITE = ROOT / "site"  # mkdocs.yml's site_dir
SITE_ENV = "PROXOPS_SITE_DIR"
RUNS_ENV = "PROXOPS_DOCS_RUNS"  # docs/hooks.py: where a build keeps its tutorials' runs
# what the site is made from; caches and build products inside those folders do not count
SOURCES = (DOCS, ROOT / "examples", ROOT / "src", ROOT / "mkdocs.yml")
NOT_SOURCES = {"__pycache__", ".pyc", ".nbi", ".nbc", ".so"}


def _tutorial(script):
    return runpy.run_path(str(TUTORIALS / script), run_name="tutorial_under_test")


def _hooks():
    pytest.importorskip("mkdocs")
    return runpy.run_path(str(DOCS / "hooks.py"))


def _newest_source_mtime() -> float:
    newest = 0.0
    for src in SOURCES:
        for f in [src] if src.is_file() else src.rglob("*"):
            if f.is_file() and not (NOT_SOURCES & {f.suffix, *f.parts}):
                newest = max(newest, f.stat().st_mtime)
    return newest


def _fresh(path: Path) -> bool:
    """`path` exists and was written after every file the site is made from was last changed."""
    return path.is_file() and path.stat().st_mtime > _newest_source_mtime()


@functools.cache
def _kept_runs() -> Path | None:
    """The folder where the build under test kept its tutorials' runs, if it is that build's."""
    runs = os.environ.get(RUNS_ENV)
    return Path(runs) if runs and _prebuilt_site() is not None else None


@functools.cache
def _prebuilt_site() -> Path | None:
    """A site already built from this checkout: ``PROXOPS_SITE_DIR`` (it must be there), else a fresh ``site/``."""
    named = os.environ.get(SITE_ENV)
    if named:
        assert (Path(named) / "index.html").is_file(), f"{SITE_ENV}={named}: no built site there"
        return Path(named)
    return SITE if _fresh(SITE / "search" / "search_index.json") else None  # the last file a build writes


def tutorial_run(name: str, tmp_path_factory) -> tuple[str, dict, Path]:
    """(what tutorial `name` printed, what it returned, its folder) at the site's size: the run the built site shows
    where its build kept it, else a run of its own."""
    kept = _kept_runs()
    if kept is not None and _fresh(kept / name / "result.pickle"):
        done = pickle.loads((kept / name / "result.pickle").read_bytes())
        return done["printed"], done["result"], kept / name
    out = tmp_path_factory.mktemp(name) / name
    printed, result = _hooks()["run_tutorial"](name, out)
    return printed, result, out


def tutorial_size(name: str) -> dict:
    """The keyword arguments the site runs tutorial `name` with."""
    return _hooks()["RUNS"][name][1]


def _python_blocks(md: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", md.read_text(), re.S | re.M)


# ------------------------------------------------------------------ tutorial 1 and the results store
@pytest.fixture(scope="module")
def controller_study(tmp_path_factory):
    printed, result, out = tutorial_run("controller-study", tmp_path_factory)
    return _tutorial("controller_study.py"), out / "study", result, printed


@pytest.mark.slow
def test_controller_tutorial_compares_the_plugin_with_the_built_ins(controller_study, capsys):
    mod, folder, result, printed = controller_study
    from proxops.study import store

    n = tutorial_size("controller-study")["states"]
    report = result["report"]
    cells = {c["label"]: c for c in report["cells"]}
    assert set(cells) == {"pd-approach", "deliberative", "glideslope", "lqr"}
    assert all(c["n_trials"] == n and c["ic_group"] == "dispersed" for c in cells.values())
    # the plugin controller and the deliberative one dock every dispersed trial (as the page shows)
    assert cells["pd-approach"]["n_docked"] == cells["deliberative"]["n_docked"] == n
    # what the tutorial prints is the store's content: capture counts and paired fuel differences from raw rows
    con = store.connect(folder)
    counts = dict(con.execute("SELECT label, count(*) FILTER (WHERE outcome_name = 'docked') FROM trials GROUP BY label").fetchall())
    assert {k: c["n_docked"] for k, c in cells.items()} == counts
    paired = dict(con.execute("""
        SELECT b.label, avg(b.fuel_l1_mps - a.fuel_l1_mps) * 100 FROM trials a JOIN trials b USING (draw_id)
        WHERE a.label = 'deliberative' AND b.label <> 'deliberative' AND a.outcome_name = 'docked' AND b.outcome_name = 'docked'
        GROUP BY b.label""").fetchall())
    mod["print_summary"](report)
    out = capsys.readouterr().out
    assert out in printed  # the summary the site shows is this report's
    for label, diff in paired.items():
        line = next(line for line in out.splitlines() if line.strip().startswith(label) and "pairs:" in line)
        assert f"{diff:+.2f} cm/s fuel" in line, (label, diff, line)
    ranked = [c["label"] for c in mod["ranking"](report)]
    fuels = [cells[k]["fuel_l1_cm_s"] for k in ranked]
    assert fuels == sorted(fuels)  # all dock: ranked by fuel
    png = result["figures"]["fuel-time"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_results_store_recipes_run_on_the_tutorial_folder(controller_study, tmp_path, monkeypatch, capsys):
    _, folder, _, _ = controller_study
    states = tutorial_size("controller-study")["states"]
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "controllers").symlink_to(folder)
    monkeypatch.chdir(tmp_path)
    blocks = _python_blocks(DOCS / "results-store.md")
    assert len(blocks) >= 6
    ns = {}
    for block in blocks:
        exec(compile(block, "docs/results-store.md", "exec"), ns)
    # the paired recipe pairs the same draws: each label's pairs are the trials both docked
    pairs = {label: n for label, n, *_ in ns["paired"].fetchall()}
    assert pairs == {"glideslope": states, "lqr": states, "pd-approach": states}
    assert len(ns["worst"]) == 3 and ns["worst"][0][2] >= ns["worst"][-1][2]
    lines = (tmp_path / "trials.csv").read_text().splitlines()
    assert lines[0] == "label,trial_id,time_s,fuel_l1_mps" and len(lines) == 1 + 4 * states  # four labels


# ------------------------------------------------------------------ tutorial 2
@pytest.mark.slow
def test_gym_tutorial_policies_fly_the_same_episodes():
    # its own run, not the site's: `evaluate` lists a round's episodes in the order they end, which pairs the two
    # policies' episodes one to one at this size and seed (checked below: the fuel term explains each difference)
    mod = _tutorial("gym_policy_eval.py")
    a = mod["evaluate"]("deliberative", episodes=8, num_envs=8, seed=4)
    b = mod["evaluate"]("approach", episodes=8, num_envs=8, seed=4)
    assert a["outcome"] == b["outcome"] == ["docked"] * 8
    # The same starts: the progress term is the same up to the two 1 cm capture spheres (100 per m), so the
    # returns differ by the fuel term (100 per m/s) and nothing else.
    diff = np.array(a["return"]) - np.array(b["return"])
    fuel = 100 * (np.array(b["fuel_l1_mps"]) - np.array(a["fuel_l1_mps"]))
    assert np.all(np.abs(diff - fuel) <= 2.0), (diff, fuel)
    # every start is at least 2.54 m from the CW origin, 2.41 m from the port: progress, the bonus, less the fuel
    assert np.all(np.array(a["return"]) > 100 * (2.54 - 0.127 - 0.01) + 10.0 - 100 * np.array(a["fuel_l1_mps"]))


def test_gym_tutorial_policy_is_a_function_of_the_observation():
    mod = _tutorial("gym_policy_eval.py")
    obs = np.array([[5.127, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [5.127, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3]])
    act = mod["approach_policy"](obs)
    np.testing.assert_allclose(act[0], [-0.02, 0.0, 0.0], rtol=0, atol=1e-15)  # 5 m out: 2 cm/s straight at the port
    assert np.all(act[1] == 0.0)  # between re-aims it coasts


# ------------------------------------------------------------------ tutorial 3
@pytest.mark.slow
def test_camera_tutorial_from_snapshot_to_camera_errors(tmp_path_factory):
    renderer_or_skip()
    _, res, _ = tutorial_run("camera", tmp_path_factory)
    assert res["snapshot"]["reason"] == 0  # markers detected at (500, 20, -10) cm
    trial = res["trial"]
    assert trial["outcome"] == "docked"
    reasons = set(trial["dropout"].tolist()) - {""}
    assert reasons == {"too close"}
    near = np.linalg.norm(trial["truth_m"] - [0.127, 0, 0], axis=1)
    assert near[trial["dropout"] == "too close"].max() < 0.25  # blind only in the last centimetres
    on_axis = res["errors"]["on_axis"]
    size = next(e for name, e in on_axis.items() if "size+offset" in name)  # the paper's size and offset estimate
    assert sorted(size) == sorted(tutorial_size("camera")["sweep_ranges_m"])
    assert size[2.5] < 1e-3 and size[12.7] < 1e-2  # range error under 0.1 % at 2.5 m, 1 % at 12.7 m
    for name in ("lights-on", "detection", "difference", "trial", "errors"):
        assert res["figures"][name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ CLI reference
def test_cli_reference_lists_every_option_with_its_default_and_limits():
    pytest.importorskip("mkdocs")
    import typer

    from proxops.cli import app

    hooks = runpy.run_path(str(DOCS / "hooks.py"))
    page = hooks["cli_reference"]()
    group = typer.main.get_command(app)
    sections = re.split(r"^## ", page, flags=re.M)[1:]
    assert [s.split("`")[1] for s in sections] == [f"proxops {n}" for n in group.commands]
    for section, (name, cmd) in zip(sections, group.commands.items()):
        rows = [r for r in section.splitlines() if r.startswith("| ") and not r.startswith("| argument")]
        assert len(rows) == len(cmd.params), name
        for p, row in zip([q for q in cmd.params if q.param_type_name == "argument"]
                          + [q for q in cmd.params if q.param_type_name == "option"], rows):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
            if p.param_type_name == "option":
                assert all(f"`{o}`" in cells[0] for o in p.opts + p.secondary_opts), (name, p.name, row)
            lo, hi = (getattr(p, k, None) if getattr(p, k, None) is not None else getattr(p.type, k, None)
                      for k in ("min", "max"))  # on the option or on its click range type
            if lo is not None:
                assert f"{lo:,}" in cells[3], (name, p.name, row)
            if hi is not None:
                assert f"{hi:,}" in cells[3], (name, p.name, row)
            if p.required:
                assert cells[2] == "required"
    run = sections[0]
    assert "| `--trials` | integer | `1` | 1 to 10,000,000 |" in run
    from proxops.truth.sensors import SENSORS

    assert "| `--sensor` | one of " + ", ".join(f"`{n}`" for n in SENSORS) + " | `exact` |" in run  # every registered sensor
    study = next(s for s in sections if s.startswith("`proxops study`"))
    assert "| `--report` / `--no-report` | flag | `--report` |" in study
    assert "| NAME | text | required |" in study


def test_cli_reference_never_gives_an_unset_option_the_default_none():
    """An option without a value of its own shows the default its help names, not `none` (which reads as the
    `none` controller or filter): `proxops run --arch` flies the deliberative controller when left out."""
    pytest.importorskip("mkdocs")
    import typer

    from proxops.cli import app

    page = runpy.run_path(str(DOCS / "hooks.py"))["cli_reference"]()
    run = re.split(r"^## ", page, flags=re.M)[1]
    arch = next(r for r in run.splitlines() if r.startswith("| `--arch` |"))
    assert [c.strip() for c in arch.split("|")[1:-1]][2] == "deliberative"
    unset = {o for cmd in typer.main.get_command(app).commands.values() for p in cmd.params
             if p.param_type_name == "option" and p.default is None and not getattr(p, "is_flag", False) for o in p.opts}
    for row in page.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        if row.startswith("| `") and any(f"`{o}`" in cells[0] for o in unset):
            assert cells[2].strip("`") != "none", row


def test_docs_say_how_to_open_the_built_site():
    """With directory URLs every link of the built site is a folder, which only a web server resolves: no page tells
    users to open site/index.html as a file, and the build instructions say how to serve it."""
    yml = (ROOT / "mkdocs.yml").read_text()
    directory_urls = re.search(r"^use_directory_urls:\s*(\w+)", yml, re.M)
    if directory_urls is not None and directory_urls.group(1) == "false":
        pytest.skip("the site is built with file links")
    pages = {"README.md": (ROOT / "README.md").read_text(), "docs/index.md": (DOCS / "index.md").read_text()}
    for name, text in pages.items():
        flat = " ".join(text.split())
        assert not re.search(r"\bopen\s+`?site/index\.html", flat, re.I), name
        assert "http.server -d site" in flat, name


def test_studies_page_lists_every_registered_sensor_and_filter():
    from proxops.gnc.estimators import ESTIMATORS
    from proxops.truth.sensors import SENSORS

    rows = re.findall(r"^\| `([\w+-]+)` \|", (DOCS / "studies.md").read_text(), re.M)
    assert set(SENSORS) <= set(rows), set(SENSORS) - set(rows)
    assert set(ESTIMATORS) <= set(rows), set(ESTIMATORS) - set(rows)


# ------------------------------------------------------------------ API reference: every public name has a summary
def _documented_objects():
    for md in sorted((DOCS / "reference").glob("*.md")):
        yield from re.findall(r"^::: ([\w.]+)", md.read_text(), re.M)


@pytest.mark.slow
def test_every_public_name_in_the_api_reference_has_a_summary_line():
    griffe = pytest.importorskip("griffe")
    loader = griffe.GriffeLoader(search_paths=[str(ROOT / "src")], docstring_parser=griffe.Parser.numpy)

    def summary(obj):
        return bool(obj.docstring and obj.docstring.value.strip() and obj.docstring.value.strip().splitlines()[0].strip())

    def attributes_section(obj):  # names a class documents in its "Attributes" section
        names = set()
        for sec in (obj.docstring.parsed if obj.docstring else []):
            if sec.kind.value == "attributes":
                for item in sec.value:
                    names |= {n.strip() for n in item.name.split(",")}
        return names

    missing, seen = [], 0

    def walk(obj, covered=frozenset()):
        nonlocal seen
        for name, m in obj.members.items():
            if name.startswith("_") or m.is_alias or (m.is_attribute and name in covered):
                continue
            seen += 1
            if not summary(m):
                missing.append(m.path)
            if m.is_class:
                walk(m, attributes_section(m))

    package = loader.load("proxops")  # once: each load() walks the whole package again
    targets = list(_documented_objects())
    assert {"proxops.sim", "proxops.gnc.records", "proxops.gnc.controllers", "proxops.truth.sensors", "proxops.gnc.estimators",
            "proxops.study.spec", "proxops.study.store", "proxops.gym"} <= set(targets)
    for t in targets:
        obj = package[t.removeprefix("proxops.")] if t != "proxops" else package
        seen += 1
        if not summary(obj):
            missing.append(obj.path)
        walk(obj, attributes_section(obj) if obj.is_class else frozenset())
    assert seen > 200
    assert not missing, f"{len(missing)} public names without a docstring summary line:\n" + "\n".join(missing)


# ------------------------------------------------------------------ the built site, in Chromium
@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The built site: the one this checkout's build left (see the module's docstring), else a strict build of our own."""
    pytest.importorskip("mkdocs")
    built = _prebuilt_site()
    if built is not None:
        return built
    renderer_or_skip()  # the build runs the camera tutorial
    out = tmp_path_factory.mktemp("site")
    env = {k: v for k, v in os.environ.items() if k != RUNS_ENV} | {"NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return out


@pytest.mark.slow
def test_site_builds_strictly_with_generated_pages(site):
    cli = (site / "reference" / "cli" / "index.html").read_text()
    assert "proxops camera-errors" in cli and "--max-time" in cli
    tut = (site / "tutorials" / "gym-policy" / "index.html").read_text()
    assert "<!-- output:" not in tut and re.search(r"\d+/\d+ docked; mean return", tut)
    for png in ("controller-study-fuel-time", "gym-policy-return-fuel", "camera-trial", "camera-errors"):
        assert (site / "tutorials" / "figures" / f"{png}.png").read_bytes()[:4] == b"\x89PNG"
    api = (site / "reference" / "sim" / "index.html").read_text()
    assert 'id="proxops.sim.driver.simulate"' in api and 'id="proxops.sim.step.step"' in api
    search = json.loads((site / "search" / "search_index.json").read_text())
    assert any(d["location"].startswith("tutorials/camera/") for d in search["docs"])


@pytest.fixture()
def served(site):
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    handler = functools.partial(Quiet, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


def _heading(page, tag):
    return page.locator(f"article {tag}").first.inner_text().replace("\u00b6", "").strip()  # less the permalink mark


@pytest.mark.slow
def test_site_opens_in_chromium(served):
    pw = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip("Debian chromium is not installed (apt-get install -y chromium)")
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--headless"])
        try:
            page = browser.new_page()
            page.goto(served + "/")
            assert _heading(page, "h1") == "proxops"
            assert _heading(page, "h2") == "Where to start"
            page.goto(served + "/tutorials/controller-study/")
            assert _heading(page, "h1") == "Your controller in a dispersed study"
            img = page.locator("article img").first
            img.scroll_into_view_if_needed()
            page.wait_for_function("img => img.complete && img.naturalWidth > 0", arg=img.element_handle(), timeout=30_000)
            assert page.title().startswith("Your controller in a dispersed study")
        finally:
            browser.close()
