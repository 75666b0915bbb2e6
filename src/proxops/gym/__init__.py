"""Gymnasium environments over the engine's batched step.

``import proxops.gym`` registers two environments:

- ``proxops/Docking-v1``, the task designed for learning (`proxops.gym.task`): normalised float32
  observations, Box(-1, 1) actions scaled to the thrusters' limit, one decision every
  `decision_dt_s`, a shaped reward with named parts, the speed limit and an optional run-time
  assurance (`proxops.gym.safety`), ``render_mode="rgb_array"``. `SB3VecEnv` runs many of its
  episodes as one batched engine state under Stable-Baselines3's `VecEnv` semantics
  (``pip install "proxops[rl]"``); `make_vec_env("proxops/Docking-v1", n_envs=N)` works as well.
- ``proxops/Docking-v0`` (`proxops.gym.v0`): the engine one time step at a time, delta-v actions
  in m/s, with a native Gymnasium vector env (`DockingVectorEnv`).

    env = gymnasium.make("proxops/Docking-v1", sensor="laser", filter="kalman")
    envs = proxops.gym.SB3VecEnv(num_envs=64, sensor="laser", filter="kalman")
"""

from __future__ import annotations

import gymnasium

from proxops.gym.docking import DockingEnvV1, TaskBatch
from proxops.gym.policy import PolicyController
from proxops.gym.safety import SimplexRTA, SpeedLimit
from proxops.gym.task import ENV_ID_V1, OBS_DIM_V1, REWARD_COMPONENTS, Observer, TaskOptions
from proxops.gym.v0 import ENV_ID, OBS_BOUND, OBS_DIM, ControllerPolicy, DockingEnv, DockingVectorEnv, EnvOptions


def __getattr__(name: str):
    if name == "SB3VecEnv":  # imported on first use: Stable-Baselines3 and torch are the optional `rl` extra
        from proxops.extras import require

        require("rl", "proxops.gym.SB3VecEnv")  # (MissingExtra, an ImportError, naming the install line)
        from proxops.gym.sb3 import SB3VecEnv

        return SB3VecEnv
    raise AttributeError(f"module 'proxops.gym' has no attribute {name!r}")


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="proxops.gym:DockingEnv", vector_entry_point="proxops.gym:DockingVectorEnv")
    if ENV_ID_V1 not in gymnasium.registry:
        gymnasium.register(id=ENV_ID_V1, entry_point="proxops.gym:DockingEnvV1")


_register()

__all__ = ["ENV_ID", "ENV_ID_V1", "OBS_BOUND", "OBS_DIM", "OBS_DIM_V1", "REWARD_COMPONENTS", "ControllerPolicy", "DockingEnv",
           "DockingEnvV1", "DockingVectorEnv", "EnvOptions", "Observer", "PolicyController", "SB3VecEnv", "SimplexRTA",
           "SpeedLimit", "TaskBatch", "TaskOptions"]
