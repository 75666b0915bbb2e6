"""Camera sensor speed: single views, batched measures and whole camera trials.

Run:
  python benchmarks/bench_camera.py [--steps N]
      full frames/s, region frames/s and sense steps/s of one view (two renders + detection).
  python benchmarks/bench_camera.py --batched [--compare OTHER_PYTHON] [--repeat R] [--trials N]
      `CameraSensor.measure` of the physical profile's camera (image formation and noise on) on
      batches of 1, 10, 100 and 400 trials whose camera positions are those a deliberative camera
      trial from 254 cm renders (recorded here first), then N camera trials run together
      (`simulate`, physical profile). With --compare, the same workload runs
      in the other interpreter (e.g. a venv with the previous commit installed), alternating
      R times with this one, and the ratios are printed. Each run also times the sensor model alone
      (`optics.expose`, noise on, per pixel value).

  python benchmarks/bench_camera.py --renderers [--repeat R]
      camera trials per hour per core with each renderer, alternating in one run: a paper-profile
      reactive camera-circles trial from (1270, 127, 94) cm and physical-profile deliberative
      camera-centroids trials (4 together) from 254 cm, with the moderngl renderer on Mesa's llvmpipe,
      the fast renderer, and moderngl on a GPU where an NVIDIA (or other hardware) EGL device is present
      (the script looks for one and says what it found).

  python benchmarks/bench_camera.py --trials-vs OTHER_SRC [--repeat R] [--with-moderngl]
      the same two camera trials (`--renderers`' cases) with the fast renderer, each in a fresh process
      whose `PYTHONPATH` is this tree's `src` or OTHER_SRC (e.g. a worktree of an earlier commit),
      alternating R times, and the ratios; with --with-moderngl also OTHER_SRC's moderngl renderer.

Rates are per CPU second of the process (all its threads), so "per core" holds on a shared
machine; wall-clock rates are printed beside them. Timing lives here, never in a test's
pass/fail (STYLE.md 8).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from proxops.truth.camera.sensor import CameraPnPSensor, CameraSensor

BATCH_SIZES = (1, 10, 100, 400)
TRIAL_STEPS_PER_SIZE = 400
IC_M = (2.54, 0.0, 0.0)


def _renderer_name(renderer) -> str:
    ctx = getattr(renderer, "ctx", None)
    return renderer.name if ctx is None else f"moderngl on {ctx.info['GL_RENDERER']}"


def _rate(fn, n: int) -> float:
    fn()  # warm up (shader compile, framebuffer allocation)
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def single_views(n: int) -> None:
    sensor = CameraSensor()
    k = sensor.k
    print(f"renderer: {_renderer_name(sensor.renderer)}, {k.width_px}x{k.height_px}, samples={sensor.renderer.samples}")
    cam = np.array([0.128 + 2.5, 0.05, -0.03])
    print(f"full frame render          : {_rate(lambda: sensor.renderer.render(cam, True), max(n // 5, 5)):8.1f} frames/s")
    plain = CameraSensor(samples=0)
    print(f"full frame render, no MSAA : {_rate(lambda: plain.renderer.render(cam, True), max(n // 5, 5)):8.1f} frames/s")
    full = CameraSensor(region_only=False)
    for range_m in (0.5, 2.5, 7.6, 12.7):
        r = np.array([[0.128 + range_m, 0.02 * range_m, -0.01 * range_m]])
        fr = _rate(lambda r=r: sensor.measure(r, None, None, 0), n)
        ffr = _rate(lambda r=r: full.measure(r, None, None, 0), max(n // 10, 3))
        print(f"sense step @ {range_m:5.1f} m region : {fr:8.1f} steps/s ({1e3 / fr:6.2f} ms)   full frame: {ffr:6.1f} steps/s ({1e3 / ffr:6.2f} ms)")
    pnp = CameraPnPSensor()
    r = np.array([[0.128 + 2.5, 0.05, -0.03]])
    print(f"sense step (PnP) @ 2.5 m   : {_rate(lambda: pnp.measure(r, None, None, 0), n):8.1f} steps/s")
    from proxops.sim import RunConfig, simulate

    for arch in ("deliberative", "reactive"):
        t = time.perf_counter()
        simulate(RunConfig(profile="physical", arch=arch), np.array([IC_M]), sensor=sensor)
        print(f"camera trial from 254 cm ({arch:12s}): {time.perf_counter() - t:6.1f} s -> {3600 / (time.perf_counter() - t):7.0f} trials/hour")


def record_trial_poses() -> np.ndarray:
    """Every camera position `measure` gets in one deliberative camera trial from 254 cm (physical profile)."""
    from proxops.sim import RunConfig, simulate

    seen = []

    class Recording(CameraSensor):
        def measure(self, r_lvlh_m, v_lvlh_mps, stream, step):
            seen.append(np.array(r_lvlh_m, float))
            return super().measure(r_lvlh_m, v_lvlh_mps, stream, step)

    simulate(RunConfig(profile="physical", arch="deliberative"), np.array([IC_M]), sensor=Recording(physical_camera().options))
    return np.concatenate(seen)


def sensor_model_ns() -> dict:
    """CPU ns per pixel value of the sensor model (`optics.expose`, noise on) on a flat 200 x 200 field at
    700 e- (about the sunlit Earth's level behind the target) and at 8 e- (the exact Poisson), best of 5."""
    from proxops.truth.camera.optics import Optics, expose

    o = Optics(enabled=True)
    out = {}
    for name, mean_e in (("700e", 700.0), ("8e", 8.0)):
        field = np.full((200, 200, 3), mean_e / o.full_well_e, np.float32)
        expose(field, o, np.random.default_rng(0))  # warm up (numba's compile or cache load)
        best = np.inf
        for i in range(5):
            cpu = time.process_time()
            expose(field, o, np.random.default_rng(i))
            best = min(best, time.process_time() - cpu)
        out[name] = 1e9 * best / field.size
    return out


def physical_camera() -> CameraSensor:
    """The camera a physical-profile trial flies: image formation on (noise, blur, the Earth behind the target)."""
    from proxops import profiles

    return profiles.PHYSICAL.sensor("camera")


def batched(poses: np.ndarray, n_trials: int) -> dict:
    """The workload one interpreter runs: measures at each batch size, then `n_trials` camera trials together.

    Both with the physical profile's camera (`physical_camera`): each measure forms its frames with noise
    drawn from per-trial streams, as in a trial."""
    from proxops.rng import Stream, trial_keys

    sensor = physical_camera()
    streams = {b: Stream(trial_keys(0, np.arange(b))["sensor"]) for b in BATCH_SIZES}
    sensor.measure(poses[:8], None, Stream(trial_keys(0, np.arange(8))["sensor"]), 0)  # warm up
    out = {"python": sys.executable, "renderer": _renderer_name(sensor.renderer), "steps_per_trial": int(poses.shape[0]),
           "sensor_ns": sensor_model_ns()}
    for b in BATCH_SIZES:
        calls = max(1, TRIAL_STEPS_PER_SIZE // b)
        batches = [poses[(c * b + np.arange(b)) % poses.shape[0]] for c in range(calls)]
        cpu, wall = time.process_time(), time.perf_counter()
        for step, r in enumerate(batches):
            sensor.measure(r, None, streams[b], step)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        out[f"b{b}"] = {"calls": calls, "cpu_s": cpu, "wall_s": wall}
    if n_trials:
        from proxops.sim import RunConfig, simulate

        rng = np.random.default_rng(12)
        r0 = np.asarray(IC_M) + rng.uniform(-0.1, 0.1, (n_trials, 3)) * np.array([1.0, 0.5, 0.5])
        cpu, wall = time.process_time(), time.perf_counter()
        simulate(RunConfig(profile="physical", arch="deliberative"), r0, sensor=sensor)
        out["trials"] = {"n": n_trials, "cpu_s": time.process_time() - cpu, "wall_s": time.perf_counter() - wall}
    return out


def _print(res: dict) -> None:
    spt = res["steps_per_trial"]
    print(f"{res['python']} ({res['renderer']}); a trial = {spt} camera sense steps")
    ns = res["sensor_ns"]
    print(f"  sensor model: {ns['700e']:6.1f} ns per pixel value at 700 e-, {ns['8e']:6.1f} at 8 e- (CPU)")
    for b in BATCH_SIZES:
        m = res[f"b{b}"]
        ts_cpu = b * m["calls"] / m["cpu_s"]
        print(f"  batch {b:4d}: {m['calls'] / m['cpu_s']:8.2f} sense steps/s/core, {ts_cpu:7.1f} trial-steps/s/core"
              f" ({b * m['calls'] / m['wall_s']:7.1f} wall) -> {3600 * ts_cpu / spt:7.0f} trials/hour/core (sense steps only)")
    if "trials" in res:
        t = res["trials"]
        print(f"  {t['n']} camera trials together (deliberative, 254 cm): {t['cpu_s']:.1f} cpu s ({t['wall_s']:.1f} wall)"
              f" -> {3600 * t['n'] / t['cpu_s']:7.0f} trials/hour/core")


def egl_devices(max_devices: int = 4) -> list[tuple[int, str]]:
    """(device index, GL_RENDERER) of each EGL device a moderngl context can be made on."""
    import moderngl

    found = []
    for i in range(max_devices):
        try:
            ctx = moderngl.create_standalone_context(backend="egl", device_index=i)
        except Exception:  # noqa: BLE001 - moderngl raises plain Exception subclasses
            continue
        name = ctx.info["GL_RENDERER"]
        ctx.release()
        if all(name != n for _, n in found):
            found.append((i, name))
    return found


def _camera_trial(profile: str, arch: str, ic_m, renderer: str, ctx=None) -> tuple[float, float, dict]:
    """CPU and wall seconds of camera trials from `ic_m` (k, 3), and their fuel (cm/s), with `renderer`
    ("fast", "moderngl"; `ctx` an EGL context for moderngl, else the default device)."""
    from dataclasses import replace

    from proxops import profiles
    from proxops.sim import RunConfig, simulate
    from proxops.truth.camera.render import Renderer

    p = profiles.get(profile)
    sensor = p.sensor("camera")
    sensor.options = replace(sensor.options, renderer=renderer)
    sensor._renderer = None
    if ctx is not None:
        o = sensor.options
        sensor._renderer = Renderer(sensor.model, sensor.k, o.sun_dir_lvlh, o.sun_intensity, o.led_intensity,
                                    samples=o.samples, ctx=ctx)
    _ = sensor.renderer
    cpu, wall = time.process_time(), time.perf_counter()
    res = simulate(RunConfig(profile=profile, arch=arch, sensor="camera"), np.asarray(ic_m, float), sensor=sensor, seed=7)
    return time.process_time() - cpu, time.perf_counter() - wall, {"fuel_cm_s": [round(100 * float(x), 3) for x in res.metrics["fuel_l1_mps"]]}


RENDERER_CASES = (
    ("paper reactive camera-circles, 1 trial from (1270, 127, 94) cm", "paper", "reactive", [[12.70, 1.27, 0.94]]),
    ("physical deliberative camera-centroids, 4 trials from 254 cm", "physical", "deliberative",
     [[2.54, 0.0, 0.0], [2.54, 0.05, 0.0], [2.54, 0.0, 0.05], [2.54, -0.05, -0.03]]),
)


def renderers(repeat: int) -> None:
    """Trials per hour per core with each renderer (module docstring), alternating in one run."""
    import moderngl

    devices = egl_devices()
    print("EGL devices: " + (", ".join(f"#{i}: {n}" for i, n in devices) or "none"))
    gpus = [(i, n) for i, n in devices if "llvmpipe" not in n.lower() and "softpipe" not in n.lower()]
    if not gpus:
        print("no GPU (hardware EGL device) on this machine: the GPU column is not measured")
    sides = [("moderngl/llvmpipe", "moderngl", None), ("fast", "fast", None)]
    if gpus:
        sides.append((f"moderngl/{gpus[0][1]}", "moderngl", moderngl.create_standalone_context(backend="egl", device_index=gpus[0][0])))
    _camera_trial("physical", "deliberative", [[0.9, 0.0, 0.0]], "fast")  # compile / load every kernel once
    for label, profile, arch, ic in RENDERER_CASES:
        cpu = {name: [] for name, _, _ in sides}
        for _ in range(repeat):
            for name, renderer, ctx in sides:  # alternate, so the machine's load falls on all alike
                c, w, extra = _camera_trial(profile, arch, ic, renderer, ctx)
                cpu[name].append(c)
                print(f"  {label} | {name:24s}: {c:7.1f} cpu s ({w:6.1f} wall) -> {3600 * len(ic) / c:8.1f} trials/hour/core,"
                      f" fuel {extra['fuel_cm_s']}", flush=True)
        base = cpu[sides[0][0]]
        for name, _, _ in sides[1:]:
            print(f"  {label}: {name} / moderngl-llvmpipe, per CPU second, each repeat: "
                  + ", ".join(f"{b / c:.2f}x" for b, c in zip(base, cpu[name])))


def _trial_worker(spec: str) -> None:
    """Run one `RENDERER_CASES` case (``index:renderer``) after a warm-up and print its CPU s as JSON."""
    index, renderer = spec.split(":")
    _camera_trial("physical", "deliberative", [[0.9, 0.0, 0.0]], renderer)  # compile / load every kernel once
    _camera_trial("paper", "reactive", [[1.0, 0.1, 0.05]], renderer)
    _, profile, arch, ic = RENDERER_CASES[int(index)]
    cpu, wall, extra = _camera_trial(profile, arch, ic, renderer)
    print(json.dumps({"cpu_s": cpu, "wall_s": wall, **extra}))


def trials_vs(other_src: Path, repeat: int, with_moderngl: bool) -> None:
    """This tree's camera trials against another tree's, each side in its own process (module docstring)."""
    import os

    here = Path(__file__).resolve().parents[1] / "src"
    sides = [("this tree, fast", here, "fast"), (f"{other_src}, fast", other_src, "fast")]
    if with_moderngl:
        sides.append((f"{other_src}, moderngl", other_src, "moderngl"))
    for index, (label, _, _, ic) in enumerate(RENDERER_CASES):
        cpu = {name: [] for name, _, _ in sides}
        for _ in range(repeat):
            for name, src, renderer in sides:  # alternate, so the machine's load falls on all alike
                env = {**os.environ, "PYTHONPATH": str(src)}
                cmd = [sys.executable, str(Path(__file__).resolve()), "--trial-worker", f"{index}:{renderer}"]
                out = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env).stdout
                res = json.loads(out.strip().splitlines()[-1])
                cpu[name].append(res["cpu_s"])
                print(f"  {label} | {name}: {res['cpu_s']:7.1f} cpu s ({res['wall_s']:6.1f} wall) ->"
                      f" {3600 * len(ic) / res['cpu_s']:8.1f} trials/hour/core, fuel {res['fuel_cm_s']}", flush=True)
        for name, _, _ in sides[1:]:
            print(f"  {label}: this tree against {name}, per CPU second, each repeat: "
                  + ", ".join(f"{o / n:.2f}x" for n, o in zip(cpu[sides[0][0]], cpu[name])), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--batched", action="store_true")
    ap.add_argument("--renderers", action="store_true")
    ap.add_argument("--compare", help="another interpreter (e.g. the previous commit's venv) to run the same workload")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--trials-vs", type=Path, help="another tree's src: its camera trials against this tree's")
    ap.add_argument("--with-moderngl", action="store_true")
    ap.add_argument("--worker", help=argparse.SUPPRESS)  # poses .npy: run the workload, print JSON
    ap.add_argument("--trial-worker", help=argparse.SUPPRESS)  # index:renderer: run one case, print JSON
    args = ap.parse_args()
    if args.trial_worker:
        _trial_worker(args.trial_worker)
        return
    if args.trials_vs:
        trials_vs(args.trials_vs.resolve(), args.repeat, args.with_moderngl)
        return
    if args.worker:
        print(json.dumps(batched(np.load(args.worker), args.trials)))
        return
    if args.renderers:
        renderers(args.repeat)
        return
    if not args.batched:
        single_views(args.steps)
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "poses.npy"
        np.save(path, record_trial_poses())
        pythons = [sys.executable] + ([args.compare] if args.compare else [])
        runs: dict[str, list[dict]] = {p: [] for p in pythons}
        for _ in range(args.repeat):
            for p in pythons:  # alternate, so the machine's load falls on both alike
                cmd = [p, str(Path(__file__).resolve()), "--worker", str(path), "--trials", str(args.trials)]
                res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1])
                _print(res)
                runs[p].append(res)
    if args.compare:
        new, old = runs[sys.executable], runs[args.compare]
        print(f"ratio (this / {args.compare}), per CPU second, each repeat:")
        for level in ("700e", "8e"):
            ratios = [o["sensor_ns"][level] / n["sensor_ns"][level] for n, o in zip(new, old)]
            print(f"  sensor model at {level}: " + ", ".join(f"{x:.2f}x" for x in ratios))
        for b in BATCH_SIZES:
            ratios = [o[f"b{b}"]["cpu_s"] / o[f"b{b}"]["calls"] / (n[f"b{b}"]["cpu_s"] / n[f"b{b}"]["calls"]) for n, o in zip(new, old)]
            print(f"  batch {b:4d}: " + ", ".join(f"{x:.2f}x" for x in ratios))
        if args.trials:
            ratios = [o["trials"]["cpu_s"] / n["trials"]["cpu_s"] for n, o in zip(new, old)]
            print(f"  {args.trials} camera trials: " + ", ".join(f"{x:.2f}x" for x in ratios))


if __name__ == "__main__":
    main()
