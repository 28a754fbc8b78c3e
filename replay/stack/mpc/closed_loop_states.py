"""The closed loop the agreement test and the benchmark share: the paper scenario on the
nominal model (5), the fast back-end, the first input applied each step
(``s <- nominal_step(s, V_0)``, unknown depth z*), the previous plan as warm start."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from replay.config.scenario import Scenario, load_scenario
from replay.resources import builtin
from replay.stack.model import nominal_step
from replay.stack.mpc.fast import FastMpc
from replay.stack.scene import build_scene
from replay.types import F64, Plan


@dataclass(frozen=True)
class ClosedLoop:
    """``states[k]`` is s(k) [px]; ``plans[k]`` the plan solved there, so the warm plan of
    state ``k`` is ``plans[k-1]`` (None at k = 0)."""

    scenario: Scenario
    z_star: F64  # [m]
    states: tuple[F64, ...]
    plans: tuple[Plan, ...]

    def warm(self, k: int) -> Plan | None:
        return self.plans[k - 1] if k > 0 else None


def paper_scenario() -> Scenario:
    """The built-in scenario ``paper``."""
    return load_scenario(builtin("scenarios", "paper"))


@lru_cache(maxsize=4)
def closed_loop(scenario: Scenario, steps: int = 100) -> ClosedLoop:
    """Run ``steps`` steps from s(0) with :class:`FastMpc` (cached per scenario)."""
    z_star = build_scene(scenario).z_star
    mpc = FastMpc(scenario, z_star)
    s = np.asarray(scenario.target.initial_features, dtype=float)
    states: list[F64] = []
    plans: list[Plan] = []
    for _ in range(steps):
        plan = mpc.solve(s, warm=plans[-1] if plans else None)
        states.append(s)
        plans.append(plan)
        s = nominal_step(s, plan.inputs[0], z_star, scenario.camera.focal_px, scenario.mpc.dt)
    return ClosedLoop(scenario, z_star, tuple(states), tuple(plans))
