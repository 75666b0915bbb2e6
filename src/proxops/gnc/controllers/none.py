"""The `none` controller: never fires (free-drift runs)."""

from __future__ import annotations

from dataclasses import dataclass

from proxops.gnc.controllers import ControllerContext, coast, register


@dataclass(frozen=True)
class Coast:
    name: str = "none"

    def init_memory(self, n_trials):
        return {}

    def command(self, nav, memory):
        return coast(nav.r_lvlh_m.shape[0])


@register("none")
def _make(ctx: ControllerContext) -> Coast:
    return Coast()
