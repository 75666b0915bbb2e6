"""Gymnasium speed: env-steps/s of the native vector env against Gymnasium's sync vector env.

The native `DockingVectorEnv` advances all its environments as one batched engine
state; `gymnasium.make_vec(..., vectorization_mode="sync")` steps 16 single
environments one after another in Python (the plain per-environment loop).
Both run the same model in this process, with the same random actions (up to a
tenth of the thruster limit) and next-step autoreset.

    python benchmarks/bench_gym.py [--profile physical] [--sensor exact] [--seconds 3]
"""

from __future__ import annotations

import argparse
import platform
import time

import gymnasium
import numpy as np

import proxops.gym as pg


def rate(envs, seconds: float) -> tuple[float, int]:
    """Env-steps per second over about `seconds` of stepping (after reset and one warm-up step)."""
    n = envs.num_envs
    obs, _ = envs.reset(seed=0)
    limit = float(envs.single_action_space.high[0])
    g = np.random.default_rng(1)
    actions = [g.uniform(-0.1 * limit, 0.1 * limit, (n, 3)) for _ in range(8)]
    envs.step(actions[0])
    steps, t0 = 0, time.perf_counter()
    while True:
        envs.step(actions[steps % 8])
        steps += 1
        dt = time.perf_counter() - t0
        if dt >= seconds and steps >= 3:
            return steps * n / dt, steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="physical")
    ap.add_argument("--sensor", default="exact")
    ap.add_argument("--filter", default="none")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 4096, 65536])
    ap.add_argument("--sync-envs", type=int, default=16)
    a = ap.parse_args()
    opts = dict(profile=a.profile, sensor=a.sensor, filter=a.filter)
    print(f"# proxops gym benchmark, {opts}, {platform.processor() or platform.machine()}, numpy {np.__version__}, "
          f"gymnasium {gymnasium.__version__}")
    print(f"{'vectorization':<22}{'num_envs':>9}{'env-steps/s':>14}{'steps timed':>13}")
    sync = gymnasium.make_vec(pg.ENV_ID, num_envs=a.sync_envs, vectorization_mode="sync", **opts)
    sync_rate, k = rate(sync, a.seconds)
    sync.close()
    print(f"{'sync (gymnasium)':<22}{a.sync_envs:>9}{sync_rate:>14.4g}{k:>13}", flush=True)
    for n in a.num_envs:
        envs = gymnasium.make_vec(pg.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **opts)
        r, k = rate(envs, a.seconds)
        envs.close()
        print(f"{'vector_entry_point':<22}{n:>9}{r:>14.4g}{k:>13}   {r / sync_rate:8.1f}x sync", flush=True)


if __name__ == "__main__":
    main()
