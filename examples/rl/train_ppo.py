"""Train PPO (Stable-Baselines3) on proxops/Docking-v1 through `SB3VecEnv`, save the policy and its learning curve.

    pip install "proxops[rl]"
    python examples/rl/train_ppo.py                      # defaults: 64 envs, 1.5M decisions, out runs/ppo-docking
    python examples/rl/train_ppo.py --steps 200000 --out runs/quick

Writes into --out: ``policy.zip`` (the SB3 model), ``task.json`` (the task's options, which
`examples/rl/policy_controller.py` rebuilds the observation from), ``curve.csv`` (per
rollout: decisions so far, wall time, mean return and docking rate of the episodes that
ended in it) and ``curve.png`` (the learning curve).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import time
from pathlib import Path

import numpy as np

DEFAULT_TASK = {"profile": "physical", "sensor": "exact", "filter": "none"}
"""The task trained by default: the `physical` profile, the paper's R-bar box of starts (the task's defaults)."""


# --8<-- [start:ppo]
def ppo_settings(num_envs: int) -> dict:
    """PPO's settings for `num_envs` environments: rollouts of 16,384 decisions, 10 epochs of minibatches of 2,048."""
    return dict(n_steps=max(16, 16384 // num_envs), batch_size=2048, n_epochs=10, gamma=0.995, gae_lambda=0.95,
                learning_rate=3e-4, clip_range=0.2, ent_coef=0.0, policy_kwargs=dict(net_arch=[64, 64], log_std_init=-1.5))
# --8<-- [end:ppo]


def train(out: Path, steps: int, num_envs: int, seed: int, task: dict) -> dict:
    """Train and save into `out`; returns a summary (wall and CPU time, final docking rate)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from proxops.gym import SB3VecEnv

    torch.set_num_threads(1)
    out.mkdir(parents=True, exist_ok=True)
    env = SB3VecEnv(num_envs=num_envs, seed=seed, **task)
    rows: list[dict] = []
    t0, c0 = time.perf_counter(), time.process_time()

    class Curve(BaseCallback):
        def _on_rollout_start(self) -> None:
            self.returns, self.docked = [], []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(info["episode"]["r"])
                    self.docked.append(info["outcome"] == "docked")
            return True

        def _on_rollout_end(self) -> None:
            if self.returns:
                rows.append({"decisions": self.num_timesteps, "wall_s": round(time.perf_counter() - t0, 1),
                             "episodes": len(self.returns), "mean_return": float(np.mean(self.returns)),
                             "docking_rate": float(np.mean(self.docked))})
                print(f"{rows[-1]['decisions']:>9} decisions  {rows[-1]['wall_s']:>7.0f} s  return {rows[-1]['mean_return']:7.2f}  "
                      f"docked {100 * rows[-1]['docking_rate']:5.1f} % of {len(self.returns)}", flush=True)

    # --8<-- [start:learn]
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **ppo_settings(num_envs))
    model.learn(steps, callback=Curve())
    # --8<-- [end:learn]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    model.save(out / "policy.zip")
    (out / "task.json").write_text(json.dumps(env.options.to_dict(), indent=2) + "\n")
    with open(out / "curve.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["decisions"])
        w.writeheader()
        w.writerows(rows)
    plot_curve(rows, out / "curve.png")
    summary = {"decisions": steps, "num_envs": num_envs, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
               "final_docking_rate": rows[-1]["docking_rate"] if rows else None}
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def plot_curve(rows: list[dict], path: Path) -> None:
    """The learning curve: mean episode return and docking rate against decisions trained."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.array([r["decisions"] for r in rows]) / 1e6
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(x, [r["mean_return"] for r in rows], color="tab:blue")
    ax.set_xlabel("decisions trained (millions)")
    ax.set_ylabel("mean episode return", color="tab:blue")
    ax2 = ax.twinx()
    ax2.plot(x, [100 * r["docking_rate"] for r in rows], color="tab:green")
    ax2.set_ylabel("episodes docked (%)", color="tab:green")
    ax2.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title("PPO on proxops/Docking-v1 (SB3VecEnv, 64 envs)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/ppo-docking"))
    ap.add_argument("--steps", type=int, default=1_500_000, help="decisions to train on, over all environments")
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--task", type=json.loads, default={}, help="task options over the defaults, as JSON")
    a = ap.parse_args()
    os.environ.setdefault("MPLBACKEND", "Agg")
    summary = train(a.out, a.steps, a.num_envs, a.seed, {**DEFAULT_TASK, **a.task})
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
