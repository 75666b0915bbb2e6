"""Check that proxops/Docking-v1 works with Stable-Baselines3 out of the box, with no warning about the env.

    python examples/rl/check_sb3.py            # PPO's defaults: learn(2048) on both vector envs (a few minutes)
    python examples/rl/check_sb3.py --quick    # n_steps=64: the same checks in seconds

It runs, recording every warning: Gymnasium's `check_env` and SB3's on the single env,
`render()` (an H x W x 3 uint8 image), and ``PPO("MlpPolicy", env).learn(2048)`` on
``make_vec_env("proxops/Docking-v1", n_envs=4)`` and on ``SB3VecEnv(num_envs=64)``.
It prints each check's time and every warning it raised, and exits 1 if a check
failed or raised a warning about the env (one issued from Gymnasium's, Stable-Baselines3's
or proxops' code: their env checkers, wrappers and vector envs).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

import gymnasium
import numpy as np

import proxops.gym as pg


def _gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make(pg.ENV_ID_V1, render_mode="rgb_array").unwrapped)
    return "passed"


def _sb3_checker():
    from stable_baselines3.common.env_checker import check_env

    check_env(gymnasium.make(pg.ENV_ID_V1).unwrapped, warn=True)
    return "passed"


def _render():
    env = gymnasium.make(pg.ENV_ID_V1, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    img = env.render()
    if not (isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8):
        raise AssertionError(f"render() gave {type(img).__name__} {getattr(img, 'shape', '')} {getattr(img, 'dtype', '')}")
    return f"{img.shape[0]}x{img.shape[1]}x3 uint8"


def _ppo(make_env, n_steps: int | None):
    from stable_baselines3 import PPO

    kw = {} if n_steps is None else {"n_steps": n_steps, "batch_size": 64, "n_epochs": 2}
    env = make_env()
    PPO("MlpPolicy", env, **kw).learn(2048 if n_steps is None else 2 * n_steps * env.num_envs)
    return f"{env.num_envs} envs, {type(env).__name__}"


ENV_WARNING_SOURCES = ("gymnasium", "stable_baselines3", "proxops")
"""Packages whose warnings are about the env (those of torch, say, are not)."""


def is_env_warning(w: warnings.WarningMessage) -> bool:
    """True for a warning issued from a file of one of `ENV_WARNING_SOURCES`."""
    parts = set(w.filename.replace("\\", "/").split("/"))
    return bool(parts & set(ENV_WARNING_SOURCES))


def checks(n_steps: int | None):
    """The checks: (name, callable returning a short result)."""
    from stable_baselines3.common.env_util import make_vec_env

    return [
        ("gymnasium check_env(Docking-v1)", _gymnasium_checker),
        ("sb3 check_env(Docking-v1)", _sb3_checker),
        ("render()", _render),
        ("PPO on make_vec_env(n_envs=4)", lambda: _ppo(lambda: make_vec_env(pg.ENV_ID_V1, n_envs=4), n_steps)),
        ("PPO on SB3VecEnv(num_envs=64)", lambda: _ppo(lambda: pg.SB3VecEnv(num_envs=64), n_steps)),
    ]


def run(n_steps: int | None = None, echo: bool = False) -> list[tuple[str, str, float, list[warnings.WarningMessage]]]:
    """Run every check recording all warnings; returns (name, result, seconds, warnings) per check.

    `n_steps` None gives PPO its defaults and ``learn(2048)``; a number gives PPO that many steps
    per rollout (batches of 64, 2 epochs) and two rollouts. `echo` prints each check as it ends.
    """
    rows = []
    for name, fn in checks(n_steps):
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                result = fn()
            except Exception as e:  # a failed check is reported, the others still run
                result = f"FAILED: {type(e).__name__}: {e}"
        rows.append((name, result, time.perf_counter() - t0, list(caught)))
        if echo:
            _print(*rows[-1])
    return rows


def _print(name: str, result: str, secs: float, seen: list) -> None:
    env = [w for w in seen if is_env_warning(w)]
    print(f"{name:34s} {secs:7.1f} s  {result}  warnings about the env: {len(env)}, others: {len(seen) - len(env)}")
    for w in seen:
        print(f"    {'env' if is_env_warning(w) else 'other'}: {w.category.__name__} ({w.filename}:{w.lineno}): {w.message}")
    sys.stdout.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="n_steps=64 instead of PPO's default 2048 (seconds, not minutes)")
    args = ap.parse_args(argv)
    rows = run(64 if args.quick else None, echo=True)
    bad = sum(any(is_env_warning(w) for w in seen) or result.startswith("FAILED") for _, result, _, seen in rows)
    print("all checks passed, no warning about the env" if not bad else f"{bad} check(s) failed or warned about the env")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
