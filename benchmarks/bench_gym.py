"""Gymnasium speed: env-steps/s of the native vector envs against stepping single environments one by one.

``proxops/Docking-v0``: the native `DockingVectorEnv` against Gymnasium's sync vector env.
``proxops/Docking-v1`` (with Stable-Baselines3 installed): `SB3VecEnv` against SB3's `DummyVecEnv`
of as many single ``gymnasium.make("proxops/Docking-v1")`` envs, the same random actions, the two
sides alternated `--rounds` times in this one process (an env-step of v1 is one decision).

The native `DockingVectorEnv` advances all its environments as one batched engine
state; `gymnasium.make_vec(..., vectorization_mode="sync")` steps 16 single
environments one after another in Python (the plain per-environment loop).
Both run the same model in this process, with the same random actions (up to a
tenth of the thruster limit) and next-step autoreset.

    python benchmarks/bench_gym.py [--profile physical] [--sensor exact] [--seconds 3] [--v1-envs 64] [--rounds 3]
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
    return _timed(envs, actions, seconds)


def _timed(envs, actions, seconds: float) -> tuple[float, int]:
    """Env-steps per second stepping `envs` through `actions` in turn for about `seconds` (after one warm-up step)."""
    n = envs.num_envs
    envs.step(actions[0])
    steps, t0 = 0, time.perf_counter()
    while True:
        envs.step(actions[steps % len(actions)])
        steps += 1
        dt = time.perf_counter() - t0
        if dt >= seconds and steps >= 3:
            return steps * n / dt, steps


def sb3_rate(envs, seconds: float) -> tuple[float, int]:
    """Env-steps per second of an SB3 VecEnv over about `seconds` (after reset and one warm-up step)."""
    n = envs.num_envs
    envs.reset()
    g = np.random.default_rng(1)
    actions = [g.uniform(-1.0, 1.0, (n, 3)).astype(np.float32) for _ in range(8)]
    return _timed(envs, actions, seconds)


def bench_v1(n: int, opts: dict, seconds: float, rounds: int) -> None:
    """SB3VecEnv against DummyVecEnv of n single v1 envs, alternated `rounds` times; prints each and the ratio."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    native = pg.SB3VecEnv(num_envs=n, seed=0, **opts)
    dummy = DummyVecEnv([lambda: gymnasium.make(pg.ENV_ID_V1, **opts) for _ in range(n)])
    dummy.seed(0)
    print(f"\n# {pg.ENV_ID_V1}, {n} envs, one env-step = one decision")
    print(f"{'round':<7}{'SB3VecEnv env-steps/s':>24}{'DummyVecEnv env-steps/s':>26}{'ratio':>9}")
    ratios = []
    for k in range(rounds):
        a, _ = sb3_rate(native, seconds)
        b, _ = sb3_rate(dummy, seconds)
        ratios.append(a / b)
        print(f"{k:<7}{a:>24.4g}{b:>26.4g}{a / b:>8.1f}x", flush=True)
    print(f"median ratio {np.median(ratios):.1f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="physical")
    ap.add_argument("--sensor", default="exact")
    ap.add_argument("--filter", default="none")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 4096, 65536])
    ap.add_argument("--sync-envs", type=int, default=16)
    ap.add_argument("--v1-envs", type=int, default=64, help="environments of the v1 comparison (0: skip it)")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the v1 comparison")
    ap.add_argument("--skip-v0", action="store_true")
    a = ap.parse_args()
    opts = dict(profile=a.profile, sensor=a.sensor, filter=a.filter)
    print(f"# proxops gym benchmark, {opts}, {platform.processor() or platform.machine()}, numpy {np.__version__}, "
          f"gymnasium {gymnasium.__version__}")
    if a.v1_envs:
        bench_v1(a.v1_envs, opts, a.seconds, a.rounds)
    if a.skip_v0:
        return
    print(f"\n# {pg.ENV_ID}, one env-step = one time step")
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
