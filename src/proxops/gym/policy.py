"""A trained ``proxops/Docking-v1`` policy as a proxops controller, for `proxops run` and studies."""

from __future__ import annotations

import numpy as np

from proxops.gnc.records import Command, NavState
from proxops.gym import task as T
from proxops.sim import Model

POLICY, BACKUP = 0, 1


class PolicyController:
    """A controller that flies a policy of the learning task: observation -> action -> desired velocity.

    It sees a `NavState` exactly as the environment builds its observation from (`proxops.gym.task.Observer`),
    so a policy flies a study as it flew the environment: one decision every `decision_dt_s`, the
    action mapped as the task's ``action`` option says, through the task's run-time assurance if
    its ``safety`` option is "simplex".

    Parameters
    ----------
    policy : callable
        ``policy(obs) -> actions``: float32 observations (n, 12) to actions (n, 3) in [-1, 1].
    options : TaskOptions or dict
        The task's options the policy was trained with (profile, decision interval, action, ...).
    name : str
        The controller's name.

    Attributes
    ----------
    options : TaskOptions
        The task's options.
    policy : callable
        The policy.
    name : str
        The controller's name.
    observe : Observer
        The task's observation.
    hold_steps : int
        Engine steps per decision.
    dt_s : float
        The task's time step, s.
    port_lvlh_m : (3,) array
        The task's docking port, m.
    limit_mps : float
        The thrusters' per-burn limit, m/s (an action of 1).
    rta : SimplexRTA or None
        The task's run-time assurance, if any.
    mode_names : tuple of str
        "policy", or "rta backup" where the run-time assurance took over.
    """

    def __init__(self, policy, options, name: str = "policy"):
        self.options = options if isinstance(options, T.TaskOptions) else T.TaskOptions.from_kwargs(dict(options))
        model = Model.build(self.options.config())
        self.policy = policy
        self.name = name
        self.observe = T.observer(self.options, model)
        self.hold_steps = T.decision_steps(self.options, model)
        self.dt_s = model.dt_s
        self.port_lvlh_m = model.port_lvlh_m
        self.limit_mps = float(model.profile.thruster.max_command_mps)
        self.rta = T.rta(self.options, model)
        self.mode_names = ("policy", "rta backup")

    def check_context(self, ctx) -> None:
        """ValueError where a run's time step or port differs from the task's (the policy would fly another task)."""
        if not np.isclose(ctx.dt_s, self.dt_s) or not np.allclose(ctx.port_lvlh_m, self.port_lvlh_m):
            raise ValueError(f"the policy was trained with dt_s={self.dt_s:g} s and the port at {self.port_lvlh_m.tolist()} m; "
                             f"this run has dt_s={ctx.dt_s:g} s and the port at {list(ctx.port_lvlh_m)} m")

    def init_memory(self, n_trials: int) -> dict:
        """No memory: the observation is the policy's whole input."""
        return {}

    def command(self, nav: NavState, memory) -> Command:
        """The policy's desired velocity for every trial in `nav`, held for one decision."""
        n = nav.r_lvlh_m.shape[0]
        obs = self.observe(nav)
        actions = np.asarray(self.policy(obs), dtype=np.float64).reshape(n, 3)
        v_des = T.desired_velocity(self.options, self.limit_mps, actions, nav)
        mode = np.zeros(n, np.int8)
        fire = np.ones(n, bool) if self.options.action == "velocity" else (actions != 0.0).any(axis=1)
        if self.rta is not None:
            v_des, speed, keep = self.rta.filter(nav.r_lvlh_m, v_des)
            mode[speed | keep] = BACKUP
            fire |= speed | keep
        return Command(v_des, fire, np.full(n, self.hold_steps, np.int64), mode)
