"""Evaluate a policy through the Gymnasium vector environment: here the built-in
deliberative controller, run as a policy on 64 environments at once.

Run it:  python examples/gym_policy.py [--episodes 64] [--profile physical]
"""

import argparse

import gymnasium
import numpy as np

import proxops.gym  # noqa: F401  (registers proxops/Docking-v0)
from proxops.gym import ControllerPolicy


def evaluate(episodes: int = 64, num_envs: int = 64, profile: str = "physical", seed: int = 0) -> dict:
    envs = gymnasium.make_vec("proxops/Docking-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                              profile=profile, sensor="laser", filter="kalman")
    policy = ControllerPolicy(envs, "deliberative")
    obs, _ = envs.reset(seed=seed)
    returns = np.zeros(num_envs)
    finished = {"outcome": [], "return": [], "time_s": [], "fuel_l1_mps": []}
    skip = np.zeros(num_envs, bool)  # next-step autoreset: the step after an episode ends is its reset
    while len(finished["outcome"]) < episodes:
        obs, reward, terminated, truncated, info = envs.step(policy(obs))
        returns += np.where(skip, 0.0, reward)
        ended = terminated | truncated
        for i in np.flatnonzero(ended):
            finished["outcome"].append(info["outcome"][i])
            finished["return"].append(returns[i])
            finished["time_s"].append(info["time_s"][i])
            finished["fuel_l1_mps"].append(info["fuel_l1_mps"][i])
        returns[ended] = 0.0
        policy.reset(ended)
        skip = ended
    envs.close()
    return {k: v[:episodes] for k, v in finished.items()}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--profile", default="physical")
    a = ap.parse_args()
    out = evaluate(a.episodes, profile=a.profile)
    docked = [o == "docked" for o in out["outcome"]]
    print(f"{sum(docked)}/{len(docked)} episodes docked; mean return {np.mean(out['return']):.2f}; "
          f"mean time {np.mean(out['time_s']):.1f} s; mean fuel {100 * np.mean(out['fuel_l1_mps']):.2f} cm/s")
