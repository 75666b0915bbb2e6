"""Tutorial: evaluate policies through the Gymnasium vector environment.

Two policies on the same episodes (the same seed draws the same initial states):
the built-in deliberative controller as a policy (`proxops.gym.ControllerPolicy`)
and a policy written here in ten lines of numpy, which any trained policy would
replace (it maps a batch of observations to a batch of actions, nothing more).

    python examples/tutorials/gym_policy_eval.py --episodes 256 --num-envs 64
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium
import numpy as np

import proxops.gym  # noqa: F401  (registers proxops/Docking-v0)
from proxops.gym import ControllerPolicy

PORT_M = np.array([0.127, 0.0, 0.0])  # the R-bar docking port in the target's LVLH frame, m
DT_S = 0.1                            # the physical profile's time step, s


def make_envs(num_envs: int):
    """The vector environment: every environment one trial of one batched engine state (laser and 6-state filter)."""
    return gymnasium.make_vec("proxops/Docking-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                              profile="physical", sensor="laser", filter="cw-kalman")


# --8<-- [start:policy]
def approach_policy(obs: np.ndarray) -> np.ndarray:
    """A hand-written policy: once a second, steer the estimated velocity toward the port.

    obs (n, 7): estimated position (m) and velocity (m/s) in LVLH, then mission time (s).
    Returns actions (n, 3): the delta-v to command, m/s (zero between the 1 s re-aims: coast).
    """
    r, v, t = obs[:, :3], obs[:, 3:6], obs[:, 6]
    to_port = PORT_M - r
    dist = np.linalg.norm(to_port, axis=1, keepdims=True)
    speed = np.clip(0.02 * dist, 0.005, 0.02)               # 2 cm/s far out, slowing to 5 mm/s at the port
    v_des = speed * to_port / np.maximum(dist, 1e-9)
    due = (np.rint(t / DT_S).astype(np.int64) % 10 == 0)[:, None]
    return np.where(due, v_des - v, 0.0)
# --8<-- [end:policy]


def evaluate(policy: str, episodes: int = 64, num_envs: int = 64, seed: int = 0) -> dict:
    """Run `episodes` episodes with `policy` ("deliberative", any registered controller, or "approach").

    One episode per environment and round, round k reset with seed `seed + k`: every
    policy flies the same initial states with the same noise. Returns lists per
    episode: outcome, return, time_s, fuel_l1_mps.
    """
    # --8<-- [start:loop]
    envs = make_envs(num_envs)
    ctrl = None if policy == "approach" else ControllerPolicy(envs, policy)
    done = {"outcome": [], "return": [], "time_s": [], "fuel_l1_mps": []}
    for k in range(-(-episodes // num_envs)):
        obs, _ = envs.reset(seed=seed + k)
        if ctrl is not None:
            ctrl.reset(np.ones(num_envs, bool))
        returns = np.zeros(num_envs)
        finished = np.zeros(num_envs, bool)  # this round's episode is over (later ones are not counted)
        while not finished.all():
            action = approach_policy(obs) if ctrl is None else ctrl(obs)
            obs, reward, terminated, truncated, info = envs.step(action)
            returns += np.where(finished, 0.0, reward)
            ended = terminated | truncated
            for i in np.flatnonzero(ended & ~finished):
                done["outcome"].append(str(info["outcome"][i]))
                done["return"].append(float(returns[i]))
                done["time_s"].append(float(info["time_s"][i]))
                done["fuel_l1_mps"].append(float(info["fuel_l1_mps"][i]))
            finished |= ended
            if ctrl is not None:
                ctrl.reset(ended)  # next-step autoreset: the controller starts afresh on the next episode
    envs.close()
    # --8<-- [end:loop]
    return {k: v[:episodes] for k, v in done.items()}


def plot(results: dict[str, dict], png: str | Path) -> Path:
    """Return against fuel of every episode, one colour per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, res in results.items():
        docked = np.array([o == "docked" for o in res["outcome"]])
        fuel = 100 * np.array(res["fuel_l1_mps"])
        ret = np.array(res["return"])
        ax.plot(fuel[docked], ret[docked], "o", ms=5, alpha=0.8, label=f"{name} (docked)")
        if (~docked).any():
            ax.plot(fuel[~docked], ret[~docked], "x", ms=6, label=f"{name} (not docked)")
    ax.set_xlabel("fuel, sum of per-axis |dv| (cm/s)")
    ax.set_ylabel("episode return")
    ax.set_title("vector env: return against fuel per episode")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return Path(png)


def print_summary(results: dict[str, dict]) -> None:
    """One line per policy: episodes docked, mean return, time and fuel."""
    for name, res in results.items():
        docked = sum(o == "docked" for o in res["outcome"])
        print(f"{name:<14}{docked:>3}/{len(res['outcome'])} docked; mean return {np.mean(res['return']):6.2f}; "
              f"mean time {np.mean(res['time_s']):6.1f} s; mean fuel {100 * np.mean(res['fuel_l1_mps']):5.2f} cm/s")


def tutorial(out_dir: str | Path, episodes: int = 16, num_envs: int = 16, seed: int = 0) -> dict:
    """Both policies on the same episodes, the summary printed and the figure written under `out_dir`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {name: evaluate(name, episodes, num_envs, seed) for name in ("deliberative", "approach")}
    print_summary(results)
    return {"results": results, "figures": {"return-fuel": plot(results, out_dir / "return-fuel.png")}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--out", default="runs/gym-policy")
    a = ap.parse_args()
    out = tutorial(a.out, a.episodes, a.num_envs)
    print(f"figure: {out['figures']['return-fuel']}")
