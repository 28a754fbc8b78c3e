"""The compiled condensed SQP (replay.stack.mpc.kernel, condensed, sqp_kernel.c)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.mpc import FastMpc, IpoptMpc, RtiMpc
from replay.stack.mpc.closed_loop_states import ClosedLoop
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.fast import STATUS_OK
from replay.stack.mpc.kernel import load_kernel
from replay.types import Plan

SamePlan = Callable[[Plan, Plan], None]

@pytest.mark.needs_compiler
def test_compiled_path_is_taken_near_the_goal(cl: ClosedLoop) -> None:
    """On this machine (a C compiler) the paper OCP is solved by the kernel: the plans of
    the closed loop past the saturated start are its converged ones, on the model (5)."""
    assert cl.plans[50].status == STATUS_OK
    assert sum(p.status == STATUS_OK for p in cl.plans) >= 90
    late = cl.plans[50]
    assert 1 <= late.iterations <= 5  # near the goal: 3-5 (replay.stack.mpc.fast docstring)


def test_stateless_and_deterministic(sc: Scenario, cl: ClosedLoop, same_plan: SamePlan) -> None:
    """The kernel's work memory carries nothing between calls: the same solve after other
    solves, and in another instance, gives the same bits."""
    a, b = FastMpc(sc, cl.z_star), FastMpc(sc, cl.z_star)
    first = a.solve(cl.states[40], warm=cl.warm(40))
    for k in (1, 2, 70):  # saturated (kernel gives up) and near-goal solves in between
        a.solve(cl.states[k], warm=cl.warm(k))
    same_plan(first, a.solve(cl.states[40], warm=cl.warm(40)))
    same_plan(first, b.solve(cl.states[40], warm=cl.warm(40)))
    rti = RtiMpc(sc, cl.z_star)
    one = rti.solve(cl.states[30], warm=cl.warm(30))
    rti.solve(cl.states[3], warm=cl.warm(3))
    same_plan(one, rti.solve(cl.states[30], warm=cl.warm(30)))


def test_without_a_compiler_the_casadi_path_agrees(
    sc: Scenario, cl: ClosedLoop, monkeypatch: pytest.MonkeyPatch
) -> None:
    """No compiler (``CC`` pointing nowhere) or ``STIBVS_MPC_COMPILE=0``: no kernel, the
    reason kept, sqpmethod solves, and its optimum is the kernel's within 1e-7."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    off = FastMpc(sc, cl.z_star)
    assert off.kernel is None and "no C compiler" in off.kernel_note
    monkeypatch.delenv("CC")
    monkeypatch.setenv("STIBVS_MPC_COMPILE", "0")
    assert FastMpc(sc, cl.z_star).kernel is None
    for k in (20, 60, 99):
        a, b = off.solve(cl.states[k], warm=cl.warm(k)), cl.plans[k]
        assert a.success and a.status != STATUS_OK
        assert abs(a.cost - b.cost) <= 1e-7 * abs(b.cost)
        assert float(np.max(np.abs(a.inputs[0] - b.inputs[0]))) <= 1e-6
    rti = RtiMpc(sc, cl.z_star)
    plan = rti.solve(cl.states[20], warm=cl.warm(20))
    assert plan.success and "no compiled kernel" in plan.status and plan.backend == "rti"


@pytest.mark.needs_compiler
def test_one_library_per_shape(sc: Scenario, cl: ClosedLoop) -> None:
    """The scenario's numbers are arguments: other weights or bounds share the library;
    another terminal mode (another set of rows) does not."""
    base = FastMpc(sc, cl.z_star).kernel_note
    other = FastMpc(sc.replace(mpc={"q": 2.0, "v_max": [0.4] * 6}), cl.z_star).kernel_note
    assert base.startswith("compiled") and other == base
    ocp_none = FastMpc(sc.replace(mpc={"terminal": "none"}), cl.z_star).ocp
    kernel, note = load_kernel(Condensed(ocp_none))
    assert kernel is not None and note != base


@pytest.mark.needs_compiler
def test_kernel_objective_and_states_are_the_plan_s(sc: Scenario, cl: ClosedLoop) -> None:
    """The kernel's states are (5) rolled from s and its objective is (9a) with the
    smallest feasible slack, as the Plan reports them."""
    mpc = FastMpc(sc, cl.z_star)
    assert mpc.kernel is not None
    s, warm = cl.states[10], cl.warm(10)
    assert warm is not None
    res = mpc.kernel.solve(mpc.ocp.shifted_inputs(warm, 1), s, cl.z_star, 12, 1e-8)
    inputs = res.v[:36].reshape(6, 6)
    rolled = np.asarray(mpc.ocp.roll(s, inputs.T, cl.z_star)).T
    np.testing.assert_allclose(res.states, rolled[1:], rtol=0, atol=1e-9)
    obj = mpc.ocp.objective(inputs, rolled)
    assert abs(res.objective * mpc.ocp.cost_scale - obj) <= 1e-9 * obj


@pytest.mark.needs_compiler
def test_active_image_bounds_agree_with_ipopt(sc: Scenario, cl: ClosedLoop) -> None:
    """(7) tightened so that a dozen predicted coordinates sit on it: the kernel's QP
    rows of (7) (not only the bounds of (6) and the (9d) row) reach IPOPT's optimum."""
    tight = sc.replace(mpc={"u_bounds": [-319.0, 57.5], "v_bounds": [-239.0, 97.0]})
    fast, ipopt, rti = (cls(tight, cl.z_star) for cls in (FastMpc, IpoptMpc, RtiMpc))
    for k in (20, 60):
        s, warm = cl.states[k], cl.warm(k)
        a, b = fast.solve(s, warm=warm), ipopt.solve(s, warm=warm)
        assert a.status == STATUS_OK and b.success
        on_bound = (np.sum(np.abs(a.states[1:, 0::2] - 57.5) < 1e-6)
                    + np.sum(np.abs(a.states[1:, 1::2] - 97.0) < 1e-6))
        assert on_bound >= 10
        assert abs(a.cost - b.cost) <= 1e-7 * abs(b.cost)
        assert float(np.max(np.abs(a.inputs[0] - b.inputs[0]))) <= 1e-6
        # one linearised step may cross the curved (7) by a little: then the converged solve
        r = rti.solve(s, warm=warm)
        assert r.success and (r.status == "rti" or "not a feasible plan" in r.status)
        assert np.all(r.states[1:, 0::2] <= 57.5 + 1e-4)
        assert np.all(r.states[1:, 1::2] <= 97.0 + 1e-4)
