"""Camera sensor speed: full frames/s, region frames/s and sense steps/s (two renders + detection).

Run: python benchmarks/bench_camera.py [--steps N]. Prints one line per measure.
Timing lives here, never in a test's pass/fail (STYLE.md 8).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from proxops.truth.camera.sensor import CameraPnPSensor, CameraSensor


def _rate(fn, n: int) -> float:
    fn()  # warm up (shader compile, framebuffer allocation)
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    args = ap.parse_args()
    n = args.steps
    sensor = CameraSensor()
    k = sensor.k
    print(f"renderer: {sensor.renderer.ctx.info['GL_RENDERER']}, {k.width_px}x{k.height_px}, samples={sensor.renderer.samples}")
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
    rb = np.column_stack([0.128 + np.linspace(0.5, 12.0, 32), np.zeros(32), np.zeros(32)])
    bps = _rate(lambda: sensor.measure(rb, None, None, 0), max(n // 20, 3))
    print(f"batch of 32 trials         : {32 * bps:8.1f} trial-steps/s")
    from proxops.sim import RunConfig, simulate

    for arch in ("deliberative", "reactive"):
        t = time.perf_counter()
        simulate(RunConfig(profile="physical", arch=arch), np.array([[2.54, 0.0, 0.0]]), sensor=sensor)
        print(f"camera trial from 254 cm ({arch:12s}): {time.perf_counter() - t:6.1f} s -> {3600 / (time.perf_counter() - t):7.0f} trials/hour/core")


if __name__ == "__main__":
    main()
