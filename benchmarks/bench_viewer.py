"""Viewer timings: page load in headless Chromium (SwiftShader) and the per-step update cost.

Run: .venv/bin/python benchmarks/bench_viewer.py
Timing lives here, never in a test's pass/fail (STYLE.md 8).
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from proxops.sim import RunConfig
from proxops.viewer.app import SceneViewer, free_port
from proxops.viewer.track import run_trial

R0_M = np.array([2.54, 1.27, 0.94])
CHROMIUM_ARGS = ["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox", "--headless"]


def per_step(n: int = 500) -> dict:
    """Server-side cost of one `show(k)`: drive the tree, send the changed poses and panel (and, heavy, paths and plots)."""
    track = run_trial(RunConfig(), R0_M)
    viewer = SceneViewer(track)
    try:
        out = {}
        for heavy in (False, True):
            t = []
            for k in range(1, n + 1):
                t0 = time.perf_counter()
                viewer.show(k, heavy=heavy)
                t.append(time.perf_counter() - t0)
            out["heavy" if heavy else "light"] = statistics.median(t) * 1e3
        t0 = time.perf_counter()
        for _ in range(2000):
            from proxops.scene.tree import drive_rpo

            drive_rpo(viewer.tree, track.r_lvlh_m[5], track.est_r_lvlh_m[5])
        out["tree_only"] = (time.perf_counter() - t0) / 2000 * 1e3
        return out
    finally:
        viewer.close()


def page_load(repeats: int = 3) -> list[float]:
    """Seconds from navigation until the page is connected and the scene has rendered a frame."""
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as d:
        state = Path(d) / "state.json"
        port = free_port()
        proc = subprocess.Popen([sys.executable, "-m", "proxops.viewer", "--port", str(port), "--paused", "--step", "600",
                                 "--state-file", str(state)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            while not state.exists():
                time.sleep(0.1)
            times = []
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=os.environ.get("PROXOPS_CHROMIUM", "/usr/bin/chromium"), args=CHROMIUM_ARGS)
                for _ in range(repeats):
                    while json.loads(state.read_text())["clients"] != 0:  # the previous page has gone
                        time.sleep(0.05)
                    page = browser.new_page(viewport={"width": 1280, "height": 720})
                    t0 = time.perf_counter()
                    page.goto(f"http://127.0.0.1:{port}/")
                    page.wait_for_selector("canvas")
                    while json.loads(state.read_text())["clients"] < 1:
                        time.sleep(0.02)
                    page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
                    times.append(time.perf_counter() - t0)
                    page.close()
                browser.close()
            return times
        finally:
            os.kill(proc.pid, signal.SIGTERM)
            proc.wait(timeout=15)


if __name__ == "__main__":
    s = per_step()
    print(f"per step (server, no client): light {s['light']:.3f} ms, heavy {s['heavy']:.3f} ms (paths + plots), tree only {s['tree_only'] * 1e3:.1f} us")
    loads = page_load()
    print("page load (connected + 2 frames, SwiftShader): " + ", ".join(f"{t:.2f} s" for t in loads))
