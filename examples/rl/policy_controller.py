"""A trained proxops/Docking-v1 policy (examples/rl/train_ppo.py) as a proxops controller: `ppo-policy`.

    proxops run --controller examples/rl/policy_controller.py --arch ppo-policy --trials 20
    proxops study examples/rl/study.toml --out runs/rl-study

The policy is read from ``policy.zip`` and the task it was trained on from ``task.json`` in the
folder `policy_dir`: by default the environment variable PROXOPS_POLICY_DIR, else
``runs/ppo-docking`` (where train_ppo.py writes, relative to the working directory) if it holds
a policy, else ``examples/rl/trained`` (the policy of the tutorial's recorded run, shipped). The controller builds the environment's observation
from what navigation knows at each decision (`proxops.gym.PolicyController`), runs the policy
deterministically and commands its desired velocity, held for the task's decision interval.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from proxops.gnc.controllers import register
from proxops.gym import PolicyController


@dataclass(frozen=True)
class PolicyParams:
    """Where the trained policy lies: a study's ``params = { policy_dir = "..." }`` is checked against this."""

    policy_dir: str = os.environ.get("PROXOPS_POLICY_DIR") or (
        "runs/ppo-docking" if Path("runs/ppo-docking/policy.zip").is_file() else str(Path(__file__).parent / "trained"))
    """Folder holding policy.zip and task.json (as train_ppo.py writes them)."""

    def __post_init__(self):
        missing = [f for f in ("policy.zip", "task.json") if not (Path(self.policy_dir) / f).is_file()]
        if missing:
            raise ValueError(f"policy_dir {self.policy_dir!r} lacks {', '.join(missing)}: train a policy first "
                             "(python examples/rl/train_ppo.py --out DIR)")


_CACHE: dict[str, object] = {}


def _load(policy_dir: str):
    """The SB3 model in `policy_dir`, loaded once per process (on the CPU, one thread)."""
    if policy_dir not in _CACHE:
        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(1)  # a study already runs one chunk per core
        _CACHE[policy_dir] = PPO.load(Path(policy_dir) / "policy.zip", device="cpu")
    return _CACHE[policy_dir]


# --8<-- [start:controller]
@register("ppo-policy", params=PolicyParams)
def make(ctx):
    p = ctx.params or PolicyParams()
    model = _load(p.policy_dir)
    task = json.loads((Path(p.policy_dir) / "task.json").read_text())
    ctrl = PolicyController(lambda obs: model.predict(obs, deterministic=True)[0], task, name="ppo-policy")
    ctrl.check_context(ctx)
    return ctrl
# --8<-- [end:controller]
