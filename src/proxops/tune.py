"""Tune a controller's declared parameters against a study's Monte Carlo results.

`tune(settings, out, executor)` searches the box `settings.space` of the
controller's parameters with NSGA-II (pymoo): each candidate runs the study's
cells on the tuning initial states (the study's states less a held-out share),
on the same executors as a study, with common random numbers (every candidate
meets the same states and noise, so differences between candidates are not
noise). Objectives are means over docked trials (fuel, time, ...); candidates
must dock at least `min_capture` of their trials. Every evaluation is stored as
it finishes, so a killed tune resumes: the search is replayed from its seed and
stored candidates are not run again.

Output in `out`: ``front.parquet`` (every evaluated candidate and its metrics),
``best.toml`` (an ``[[archs]]`` entry any study can load), ``tune.html`` (the
Pareto front, convergence and the held-out comparison) and ``tune.json``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from proxops.gnc import controllers
from proxops.profiles import PROFILES
from proxops.study import runner, store
from proxops.study.spec import ArchEntry, StudySpec

OBJECTIVES = {
    # name: (trials-table metric, scale, meaning)
    "fuel": ("fuel_l1_mps", 100.0, "mean fuel over docked trials, L1 (cm/s)"),
    "fuel_l2": ("fuel_l2_mps", 100.0, "mean fuel over docked trials, L2 (cm/s)"),
    "time": ("time_s", 1.0, "mean time to dock (s)"),
    "contact": ("contact_speed_l2_mps", 100.0, "mean contact speed, L2 (cm/s)"),
    "burns": ("n_burns", 1.0, "mean number of burns"),
}
"""What a tune can minimise."""

PENALTY = 1e9
"""Objective value of a candidate that docked no trial (or that its parameter model refused)."""

SETTINGS_FILE, EVALS_FILE, FRONT_FILE, BEST_FILE, REPORT_FILE = "tune.json", "evaluations.json", "front.parquet", "best.toml", "tune.html"


class TuneError(ValueError):
    """Settings a tune cannot use; the message names the option or field."""


@dataclass(frozen=True)
class TuneSettings:
    """What to tune, against what, and how hard."""

    arch: str
    study: StudySpec
    space: dict[str, tuple[float, float]]
    objectives: tuple[str, ...] = ("fuel", "time")
    min_capture: float = 1.0
    holdout: float = 0.3
    budget: int = 200
    pop_size: int = 20
    base: ArchEntry | None = None
    """The study's entry for `arch` (its plugin and settings), or None for the registered controller as the profile sets it."""

    def digest(self) -> str:
        """Everything that determines the evaluations (not the budget: a larger budget continues a tune)."""
        d = {"arch": self.arch, "study": self.study.digest(), "space": self.space, "objectives": self.objectives,
             "min_capture": self.min_capture, "holdout": self.holdout, "pop_size": self.pop_size,
             "base": None if self.base is None else self.base.model_dump(mode="json")}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def numeric_fields(arch: str) -> dict[str, float | None]:
    """The float parameters of controller `arch`'s declared model, with their defaults (None if none)."""
    model = controllers.params_model(arch)
    if model is None:
        return {}
    if dataclasses.is_dataclass(model):
        hints = typing.get_type_hints(model)
        return {f.name: (f.default if f.default is not dataclasses.MISSING else None)
                for f in dataclasses.fields(model) if hints[f.name] is float}
    return {k: (f.default if isinstance(f.default, (int, float)) else None)
            for k, f in model.model_fields.items() if f.annotation is float}


def default_space(arch: str, base: dict) -> dict[str, tuple[float, float]]:
    """Half to twice the starting value of every positive float parameter."""
    out = {}
    for name, default in numeric_fields(arch).items():
        v = base.get(name, default)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < math.inf:
            out[name] = (0.5 * float(v), 2.0 * float(v))
    return out


def parse_space(items: list[str], arch: str) -> dict[str, tuple[float, float]]:
    """``NAME=LOW:HIGH`` options (TuneError naming --space)."""
    fields = numeric_fields(arch)
    out = {}
    for text in items:
        name, sep, rng = text.partition("=")
        lo, colon, hi = rng.partition(":")
        try:
            bounds = (float(lo), float(hi))
        except ValueError:
            bounds = None
        if not sep or not colon or bounds is None:
            raise TuneError(f"option '--space': expected NAME=LOW:HIGH, got {text!r}")
        if name not in fields:
            raise TuneError(f"option '--space': {name!r} is not a float parameter of {arch!r}; its float parameters: "
                            f"{', '.join(fields) or 'none'}")
        if not (math.isfinite(bounds[0]) and math.isfinite(bounds[1]) and bounds[0] < bounds[1]):
            raise TuneError(f"option '--space': {name} needs finite LOW < HIGH, got {rng!r}")
        out[name] = bounds
    return out


def split_states(spec: StudySpec, holdout: float) -> tuple[np.ndarray, np.ndarray]:
    """(tuning, held-out) state indices: a seeded share of the study's initial states is kept for the final comparison."""
    n = len(spec.initial_conditions_cm())
    if n < 2:
        raise TuneError(f"the study has {n} initial state; a tune needs at least 2, to hold some out")
    order = np.random.default_rng([spec.seed, 0x54554E45]).permutation(n)  # "TUNE"
    k = min(n - 1, max(1, round(holdout * n)))
    return np.sort(order[k:]), np.sort(order[:k])


def _tasks(settings: TuneSettings, states: np.ndarray) -> list[runner.ChunkTask]:
    """The study's chunks for the tuned controller at its starting settings, restricted to `states`."""
    base = settings.base or ArchEntry(name=settings.arch)
    spec = settings.study.model_copy(update={"archs": [base]})
    out = []
    for t in runner.plan(spec):
        keep = np.isin(t.ic_index, states)
        if keep.any():
            fields = ("trial_ids", "draw_ids", "ic_index", "rep", "r0_m", "v0_mps")
            out.append(dataclasses.replace(t, **{f: getattr(t, f)[keep] for f in fields},
                                           params={k: v[keep] for k, v in t.params.items()},
                                           record=np.zeros(int(keep.sum()), bool)))
    return out


def candidate_params(settings: TuneSettings, x: np.ndarray) -> dict:
    base = dict((settings.base.params if settings.base else {}) or {})
    return {**base, **{name: float(v) for name, v in zip(settings.space, x)}}


def _key(params: dict) -> str:
    return json.dumps(params, sort_keys=True)


def evaluate(settings: TuneSettings, candidates: list[dict], tasks: list[runner.ChunkTask], executor) -> list[dict]:
    """Run every candidate's trials (all candidates' chunks together on the executor); one summary per candidate."""
    work, valid = [], []
    for i, p in enumerate(candidates):
        ok = True
        for profile in settings.study.profiles:
            try:
                prof = PROFILES[profile]
                controllers.resolve_params(settings.arch, prof.controller_params.get(settings.arch), p)
            except ValueError:
                ok = False
        valid.append(ok)
        if ok:
            frozen = controllers.freeze_params(p)
            work += [dataclasses.replace(t, name=f"{i}:{t.name}", label=f"candidate-{i}",
                                         cfg=dataclasses.replace(t.cfg, arch_params=frozen)) for t in tasks]
    rows = {i: [] for i in range(len(candidates))}
    for name, r, _ in executor.map_unordered(runner.run_chunk, work):
        rows[int(name.split(":", 1)[0])].append(r)
    for parts in rows.values():  # in trial order, not the order workers finished in: the means' sums are the same bits
        parts.sort(key=lambda r: int(r["trial_id"][0]))
    return [_summary(settings, p, ok, rows[i]) for i, (p, ok) in enumerate(zip(candidates, valid))]


def _summary(settings: TuneSettings, params: dict, valid: bool, parts: list[dict]) -> dict:
    out = {"params": params, "valid": valid}
    if not valid or not parts:
        return out | {"n_trials": 0, "n_docked": 0, "capture_rate": 0.0} | {o: PENALTY for o in settings.objectives}
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    docked = cat["outcome_name"] == "docked"
    out |= {"n_trials": int(docked.size), "n_docked": int(docked.sum()), "capture_rate": float(docked.mean())}
    for o in settings.objectives:
        metric, scale, _ = OBJECTIVES[o]
        out[o] = float(cat[metric][docked].mean() * scale) if docked.any() else PENALTY
    return out


class _Store:
    """The tune folder: settings, every evaluation so far (written after each generation)."""

    def __init__(self, out: Path, settings: TuneSettings):
        self.out = Path(out)
        self.settings = settings
        self.evals: dict[str, dict] = {}
        path = self.out / SETTINGS_FILE
        if path.exists():
            old = _read_json(path)
            if not isinstance(old, dict) or not isinstance(old.get("digest"), str):
                raise TuneError(f"the tune settings {path} are not a tune's (a JSON object with its digest); it was "
                                "edited or is not proxops's: restore it or use another folder")
            if old["digest"] != settings.digest():
                raise TuneError(f"{self.out} holds another tune (digest {old['digest']}, this one {settings.digest()}); "
                                "use another folder")
            ev = self.out / EVALS_FILE
            if ev.exists():
                self.evals = {_key(e["params"]): e for e in _evaluations(ev, settings)}

    def start(self) -> None:
        self.out.mkdir(parents=True, exist_ok=True)
        s = self.settings
        store.write_json_atomic(self.out / SETTINGS_FILE, {
            "digest": s.digest(), "arch": s.arch, "study": json.loads(s.study.canonical_json()),
            "space": s.space, "objectives": list(s.objectives), "min_capture": s.min_capture, "holdout": s.holdout,
            "pop_size": s.pop_size, "base": None if s.base is None else s.base.model_dump(mode="json"),
        })

    def save(self) -> None:
        store.write_json_atomic(self.out / EVALS_FILE, list(self.evals.values()))


def _read_json(path: Path):
    """A tune file's JSON; `TuneError` naming the file when it cannot be read or parsed."""
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except OSError as e:
        raise TuneError(f"cannot read {path}: {e.strerror or e}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise TuneError(f"{path} is not valid JSON ({e}); it was damaged or edited: restore it, or delete it to "
                        "start the tune afresh") from None


def _evaluations(path: Path, settings: TuneSettings) -> list[dict]:
    """The stored evaluations, each checked to hold what resuming reads (`TuneError` naming the file and entry)."""
    evals = _read_json(path)
    if not isinstance(evals, list):
        raise TuneError(f"{path} is not a list of evaluations; restore it, or delete it to evaluate the candidates again")
    needs = ("capture_rate", *settings.objectives)
    for i, e in enumerate(evals):
        ok = isinstance(e, dict) and isinstance(e.get("params"), dict) and all(
            isinstance(e.get(k), (int, float)) and not isinstance(e.get(k), bool) for k in needs)
        if not ok:
            raise TuneError(f"{path}: evaluation {i} is not a stored candidate (it needs params and numeric "
                            f"{', '.join(needs)}); restore the file, or delete it to evaluate the candidates again")
    return evals


def tune(settings: TuneSettings, out: Path, executor, progress=None) -> dict:
    """Run (or resume) the search; write the outputs; returns the summary written to ``tune.json``'s ``result``."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem
    from pymoo.problems.static import StaticProblem

    folder = _Store(out, settings)
    tuning, held = split_states(settings.study, settings.holdout)
    tasks = _tasks(settings, tuning)
    lo = np.array([b[0] for b in settings.space.values()])
    hi = np.array([b[1] for b in settings.space.values()])
    problem = Problem(n_var=len(lo), n_obj=len(settings.objectives), n_ieq_constr=1, xl=lo, xu=hi)
    algo = NSGA2(pop_size=settings.pop_size)
    algo.setup(problem, termination=("n_eval", settings.budget), seed=settings.study.seed % 2**32, verbose=False)
    Path(out).mkdir(parents=True, exist_ok=True)
    with store.locked(Path(out), what="tune folder"):  # a second tune into the folder is refused at once (StoreError)
        folder.start()
        while algo.has_next():
            pop = algo.ask()
            cands = [candidate_params(settings, x) for x in pop.get("X")]
            todo = list({_key(c): c for c in cands if _key(c) not in folder.evals}.values())
            for c, e in zip(todo, evaluate(settings, todo, tasks, executor)):
                folder.evals[_key(c)] = e | {"evaluation": len(folder.evals)}
            folder.save()
            got = [folder.evals[_key(c)] for c in cands]
            F = np.array([[e[o] for o in settings.objectives] for e in got])
            G = np.array([[settings.min_capture - e["capture_rate"]] for e in got])
            algo.evaluator.eval(StaticProblem(problem, F=F, G=G), pop)
            algo.tell(infills=pop)
            if progress:
                progress(min(algo.evaluator.n_eval, settings.budget), settings.budget)
        result = _finish(settings, folder, held, executor)
    return result


def pareto_mask(F: np.ndarray) -> np.ndarray:
    """Rows of F (n, k) no other row dominates (all objectives minimised)."""
    n = len(F)
    keep = np.ones(n, bool)
    for i in range(n):
        others = np.delete(F, i, axis=0)
        keep[i] = not np.any(np.all(others <= F[i], axis=1) & np.any(others < F[i], axis=1))
    return keep


def _finish(settings: TuneSettings, folder: _Store, held: np.ndarray, executor) -> dict:
    import pyarrow as pa
    import pyarrow.parquet as pq

    evals = sorted(folder.evals.values(), key=lambda e: e["evaluation"])
    objs = settings.objectives
    F = np.array([[e[o] for o in objs] for e in evals])
    feasible = np.array([e["valid"] and e["capture_rate"] >= settings.min_capture for e in evals])
    front = np.zeros(len(evals), bool)
    if feasible.any():
        idx = np.flatnonzero(feasible)
        front[idx[pareto_mask(F[idx])]] = True
    cols = {"evaluation": [e["evaluation"] for e in evals]}
    for name in settings.space:
        cols[name] = [e["params"][name] for e in evals]
    for k in ("capture_rate", "n_trials", "n_docked", *objs):
        cols[k] = [e[k] for e in evals]
    cols["feasible"], cols["on_front"] = feasible.tolist(), front.tolist()
    tmp = folder.out / (FRONT_FILE + ".tmp")
    pq.write_table(pa.table(cols), tmp)
    tmp.replace(folder.out / FRONT_FILE)

    best = None
    if feasible.any():  # the feasible candidate best in the first objective
        best = evals[int(np.flatnonzero(feasible)[np.argmin(F[feasible, 0])])]
    held_tasks = _tasks(settings, held)
    start = dict((settings.base.params if settings.base else {}) or {})
    compare = [("starting settings", start)] + ([("tuned", best["params"])] if best else [])
    held_out = []
    for (label, _), e in zip(compare, evaluate(settings, [p for _, p in compare], held_tasks, executor)):
        held_out.append({"label": label} | e)
    base = settings.base or ArchEntry(name=settings.arch)
    if best is not None:
        entry = {"name": settings.arch, "label": f"{settings.arch}-tuned"}
        if base.plugin:
            entry["plugin"] = base.plugin
        entry["params"] = best["params"]
        _write_best(folder.out / BEST_FILE, entry, settings)
    result = {"n_evaluations": len(evals), "n_feasible": int(feasible.sum()), "n_front": int(front.sum()),
              "best": best, "held_out": held_out, "held_out_states": held.tolist()}
    summary = json.loads((folder.out / SETTINGS_FILE).read_text()) | {"result": result, "finished_unix_s": time.time()}
    store.write_json_atomic(folder.out / SETTINGS_FILE, summary)
    _write_html(folder.out / REPORT_FILE, settings, evals, F, feasible, front, held_out)
    return result


def held_out_warning(result: dict, min_capture: float) -> str | None:
    """What to tell a user whose tuned candidate docks less than `min_capture` of the held-out states' trials
    (`tune`'s result), None where it docks enough or there is no tuned candidate."""
    tuned = next((h for h in result["held_out"] if h["label"] == "tuned"), None)
    if tuned is None or tuned["capture_rate"] >= min_capture:
        return None
    return (f"the tuned candidate docks {tuned['capture_rate']:.1%} of the held-out states' trials "
            f"({tuned['n_docked']} of {tuned['n_trials']}), below --min-capture {min_capture:.1%}: it may be fitted to "
            "the tuning states; check it on more states (a larger --holdout, or a study of its own) before using it")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v)
    return repr(float(v))


def _relative_to(path: Path, folder: Path) -> str:
    """`path` relative to `folder` (POSIX separators), or as it is where it cannot be (another drive)."""
    import os

    try:
        return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()
    except ValueError:
        return str(path)


def _write_best(path: Path, entry: dict, settings: TuneSettings) -> None:
    params = ", ".join(f"{k} = {_toml_value(v)}" for k, v in entry["params"].items())
    lines = [f"# proxops tune {settings.arch}: the feasible candidate with the least {OBJECTIVES[settings.objectives[0]][2]}",
             "[[archs]]", f"name = {json.dumps(entry['name'])}", f"label = {json.dumps(entry['label'])}"]
    if "plugin" in entry:  # relative to this file's folder, as a study file's plugin is to the study file
        lines.append(f"plugin = {json.dumps(_relative_to(Path(entry['plugin']), path.parent))}")
    lines.append(f"params = {{ {params} }}")
    from proxops.io import write_atomic

    write_atomic(path, lambda tmp: Path(tmp).write_text("\n".join(lines) + "\n"))


def _write_html(path: Path, settings: TuneSettings, evals, F, feasible, front, held_out) -> None:
    import base64
    import html
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from proxops.io import write_atomic
    from proxops.report.stats import wilson_interval

    objs = settings.objectives
    figs = []
    ok = F[:, 0] < PENALTY
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    if len(objs) >= 2:
        ax.scatter(F[ok & ~feasible, 1], F[ok & ~feasible, 0], s=10, c="#bbbbbb", label="infeasible (capture too low)")
        ax.scatter(F[feasible & ~front, 1], F[feasible & ~front, 0], s=12, c="#7aa6d6", label="feasible")
        order = np.argsort(F[front, 1])
        ax.plot(F[front, 1][order], F[front, 0][order], "o-", c="#d0621b", label="Pareto front")
        ax.set_xlabel(OBJECTIVES[objs[1]][2])
    else:
        ax.scatter(np.flatnonzero(ok), F[ok, 0], s=10)
        ax.set_xlabel("evaluation")
    ax.set_ylabel(OBJECTIVES[objs[0]][2])
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    figs.append(("Candidates and the Pareto front", fig))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    best = np.minimum.accumulate(np.where(feasible, F[:, 0], np.inf))
    shown = np.isfinite(best)
    ax.step(np.arange(1, len(best) + 1)[shown], best[shown], where="post")
    ax.set_xlabel("evaluations")
    ax.set_ylabel(f"best feasible: {OBJECTIVES[objs[0]][2]}")
    ax.grid(alpha=0.3)
    figs.append(("Convergence", fig))
    imgs = []
    for title, f in figs:
        buf = io.BytesIO()
        f.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        plt.close(f)
        imgs.append(f"<h2>{html.escape(title)}</h2><img alt='{html.escape(title)}' "
                    f"src='data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}'>")
    rows = []
    for h in held_out:
        lo_ci, hi_ci = wilson_interval(h["n_docked"], h["n_trials"]) if h["n_trials"] else (0.0, 0.0)
        vals = "".join(f"<td>{h[o]:.3f}</td>" if h[o] < PENALTY else "<td>&ndash;</td>" for o in objs)
        params = html.escape(", ".join(f"{k} = {v:.4g}" for k, v in h["params"].items() if k in settings.space))
        rows.append(f"<tr><td>{html.escape(h['label'])}</td><td>{h['n_trials']}</td>"
                    f"<td>{h['capture_rate']:.1%} [{lo_ci:.1%}, {hi_ci:.1%}]</td>{vals}<td>{params}</td></tr>")
    head = "".join(f"<th>{html.escape(OBJECTIVES[o][2])}</th>" for o in objs)
    st = settings.study
    text = (f"<!doctype html><html><head><meta charset='utf-8'><title>proxops tune {html.escape(settings.arch)}</title>"
            "<style>body{font-family:system-ui,sans-serif;max-width:1000px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}</style></head><body>"
            f"<h1>proxops tune <em>{html.escape(settings.arch)}</em> on {html.escape(st.name)}</h1>"
            f"<p>{len(evals)} candidates evaluated ({int(feasible.sum())} dock at least {settings.min_capture:.0%} of their "
            f"trials, {int(front.sum())} on the front); search space: "
            + html.escape(", ".join(f"{k} in [{a:g}, {b:g}]" for k, (a, b) in settings.space.items()))
            + f"; profiles {html.escape(', '.join(st.profiles))}; seed {st.seed}. Every candidate ran the same tuning states with the "
            "same noise.</p>" + "".join(imgs)
            + "<h2>Held-out initial states</h2><p>The tuned candidate and the starting settings on the initial states the "
            "search never saw (capture rate with its Wilson 95 % interval).</p>"
            f"<table><tr><th>settings</th><th>trials</th><th>captured</th>{head}<th>parameters</th></tr>{''.join(rows)}</table>"
            "</body></html>")
    write_atomic(path, lambda tmp: Path(tmp).write_text(text))
