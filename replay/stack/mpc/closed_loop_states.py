"""The closed loop the agreement test and the benchmark share: the paper scenario with the
paper's input box (6) (``paper-box.toml``), unknown depth and the weights of ``r_scale = 1``
(:func:`paper_scenario`), on the nominal model (5), the fast back-end, the first input
applied each step (``s <- nominal_step(s, V_0)``, unknown depth z*), the previous plan as
warm start."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from replay.config.scenario import Scenario, load_scenario
from replay.resources import builtin
from replay.stack.model import nominal_step
from replay.stack.mpc.fast import FastMpc
from replay.stack.scene import build_scene
from replay.stack.weights import derive_weights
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
    """The solver tests' and the benchmark's OCP: ``datasets/scenarios/paper-box.toml`` (the
    paper's box (6)) with unknown depth and R, P, eps0, alpha_Ef of ``r_scale = 1``
    (:mod:`replay.stack.weights`). Not the shipped weights: under the weight rule's R the
    nominal loop (5) from s(0) comes to rest 15.96 px from s* (V -> 0, the error in the
    left null space of L), so it has no converged phase to test the solvers on."""
    sc = load_scenario(builtin("scenarios", "paper-box"))
    w = derive_weights(sc.target.desired_features, build_scene(sc).z_star, sc.camera.focal_px,
                       sc.mpc.dt, sc.mpc.v_max, sc.noise.feature_sigma_px, sc.mpc.q, 1.0)
    return sc.replace(mpc={"depth": "unknown", "r_trans": w.r_trans, "r_rot": w.r_rot,
                           "p": w.p},
                      trigger={"eps0": w.eps0, "alpha_ef": w.alpha_ef})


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
