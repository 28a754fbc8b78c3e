"""The real-time-iteration back-end (``backend = "rti"``, replay.mpc.rti)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.mpc import FastMpc, RtiMpc, make_mpc
from replay.stack.mpc.closed_loop_states import ClosedLoop
from replay.stack.mpc.ocp import verified
from verify.workflows.sweep import run_kinematic


@pytest.mark.needs_compiler
def test_rti_is_one_iteration_near_the_converged_solve(cl: ClosedLoop) -> None:
    fast, rti = FastMpc(cl.scenario, cl.z_star), RtiMpc(cl.scenario, cl.z_star)
    nlp = rti.ocp.nlp
    g_of = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
    gaps, iterations = [], []
    for k, s in enumerate(cl.states):
        a, b = fast.solve(s, warm=cl.warm(k)), rti.solve(s, warm=cl.warm(k))
        assert b.backend == "rti" and b.success
        # the plan is the model's: states rolled from s by (5), inside (6), (7), (9d)
        w = rti.ocp.pack(b.inputs, b.states)
        assert np.allclose(b.states[0], s)
        g = np.asarray(g_of(w, rti.ocp.params(s, cl.z_star))).reshape(-1)
        assert verified(rti.ocp, w, g)
        gaps.append((b.cost - a.cost) / abs(a.cost))
        iterations.append(b.iterations)
    # the first call (no previous plan) is the converged SQP; the others one iteration
    assert "no previous plan" in rti.solve(cl.states[0]).status
    assert iterations.count(1) >= 95
    assert min(gaps) >= -1e-6  # never below the converged optimum
    assert float(np.median(gaps)) < 1e-4


def test_rti_closed_loop_matches_the_converged_one_within_one_percent(sc: Scenario) -> None:
    fast, _ = run_kinematic(sc, "self")
    rti, _ = run_kinematic(sc.replace(mpc={"backend": "rti"}), "self")
    assert rti.steps == fast.steps == sc.run.steps
    assert abs(rti.vta_calls - fast.vta_calls) <= 0.01 * fast.vta_calls
    err, ref = rti.final_error_px_truth, fast.final_error_px_truth
    assert abs(err - ref) <= 0.01 * ref
    assert rti.failed_solves == 0


def test_make_mpc_builds_the_rti_backend(sc: Scenario, cl: ClosedLoop) -> None:
    mpc = make_mpc(sc.replace(mpc={"backend": "rti"}), cl.z_star)
    assert isinstance(mpc, RtiMpc) and mpc.backend == "rti"
