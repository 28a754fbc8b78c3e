"""Tests of the OCP (9a)-(9d) back-ends (replay.stack.mpc)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.model import interaction_matrix, predict
from replay.stack.mpc import FastMpc, IpoptMpc, Mpc, make_mpc
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop
from replay.stack.mpc.opti_reference import OptiMpc
from replay.stack.scene import build_scene
from replay.types import Plan

AGREE = 1e-6  # relative cost and absolute first-input agreement, fast vs ipopt
BOUND_TOL = 1e-6


def _lq_first_input(sc: Scenario, z: np.ndarray, e0: np.ndarray) -> np.ndarray:
    """Batch LQ of the linearised (5) at s*: A = I, B = dt L(z*, s*), terminal P = pI,
    by the backward Riccati recursion over N steps; returns V_0 = -K_0 e0."""
    m = sc.mpc
    b = m.dt * interaction_matrix(sc.target.desired_features, z, sc.camera.focal_px)
    q, r = m.q * np.eye(8), np.diag([m.r_trans] * 3 + [m.r_rot] * 3)
    p = m.p * np.eye(8)
    k = np.zeros((6, 8))
    for _ in range(m.horizon):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p)
        p = q + p - p @ b @ k
    return np.asarray(-k @ e0)


@pytest.mark.parametrize("amp, rtol", [(1.0, 2e-2), (0.1, 2e-3), (0.01, 2e-4)])
def test_oracle_small_error_matches_riccati(sc: Scenario, amp: float, rtol: float) -> None:
    """Unconstrained, terminal 'none', error ~amp px: the first input is the LQ one.

    The tolerance: the linearisation neglects dt (dL/ds e) V, whose relative size is
    about |e| / |s*| (the Tz column u/z changes by e/u, u ~ 60 px): first order in the
    error. Measured: 1.14e-2 at 1 px, 1.14e-3 at 0.1 px, 1.14e-4 at 0.01 px (exactly
    linear); the tolerance is twice that, so a wrong R, P, dt or sign fails at any size.
    """
    s2 = sc.replace(mpc={"terminal": "none"})
    z = build_scene(s2).z_star
    e0 = amp * np.array([1.0, -0.5, 0.3, 0.8, -1.0, 0.2, -0.4, 0.6])
    plan = FastMpc(s2, z).solve(np.asarray(s2.target.desired_features) + e0)
    assert plan.success
    v_lq = _lq_first_input(s2, z, e0)
    err = np.linalg.norm(plan.inputs[0] - v_lq) / np.linalg.norm(v_lq)
    assert err <= rtol, err
    assert np.all(np.abs(plan.inputs) < 0.5 * np.asarray(s2.mpc.v_max))  # unconstrained


def _check_bounds(sc: Scenario, plan: Plan) -> None:
    m = sc.mpc
    assert np.all(np.abs(plan.inputs) <= np.asarray(m.v_max) + BOUND_TOL)
    x = plan.states[1:]
    assert np.all(x[:, 0::2] >= m.u_bounds[0] - BOUND_TOL)
    assert np.all(x[:, 0::2] <= m.u_bounds[1] + BOUND_TOL)
    assert np.all(x[:, 1::2] >= m.v_bounds[0] - BOUND_TOL)
    assert np.all(x[:, 1::2] <= m.v_bounds[1] + BOUND_TOL)


def test_closed_loop_plans_respect_6_and_7(sc: Scenario, cl: ClosedLoop) -> None:
    for plan in cl.plans:
        assert plan.success, plan.status
        _check_bounds(sc, plan)
        np.testing.assert_allclose(
            plan.states, predict(plan.states[0], plan.inputs, cl.z_star, 600.0, 0.1),
            atol=1e-6)
    err = np.linalg.norm(cl.states[-1] - np.asarray(sc.target.desired_features))
    assert err < 0.1 * np.linalg.norm(cl.states[0] - np.asarray(sc.target.desired_features))


def test_plan_record_fields(sc: Scenario, cl: ClosedLoop) -> None:
    first, last = cl.plans[0], cl.plans[-1]
    a = sc.trigger.alpha_ef
    assert first.terminal_value > a and first.terminal_active and not first.terminal_met
    assert last.terminal_met and not last.terminal_active
    assert first.cost > first.cost_nominal  # the soft-(9d) penalty is paid
    assert math.isclose(last.cost, last.cost_nominal, rel_tol=1e-9)
    assert first.backend == "fast" and first.fallback == "" and first.iterations > 0
    assert first.solve_ms > 0 and first.cpu_ms >= 0


@pytest.mark.parametrize("cls", [FastMpc, IpoptMpc])
def test_hard_terminal_from_paper_s0_fails_as_data(sc: Scenario, cls: type[FastMpc]) -> None:
    s2 = sc.replace(mpc={"terminal": "hard", "max_iter": 20})
    z = build_scene(s2).z_star
    mpc = cls(s2, z)
    s0 = np.asarray(s2.target.initial_features)
    plan = mpc.solve(s0)
    assert not plan.success and plan.fallback == "zero" and plan.status
    assert np.all(plan.inputs == 0) and np.all(plan.states == s0)
    warm = closed_loop(sc).plans[0]
    plan2 = mpc.solve(s0, warm=warm, shift=2)
    assert not plan2.success and plan2.fallback == "shifted"
    vm = np.asarray(s2.mpc.v_max)
    clipped = np.clip(warm.inputs, -vm, vm)  # the fallback clips to (6)
    np.testing.assert_array_equal(plan2.inputs[:-2], clipped[2:])
    np.testing.assert_array_equal(plan2.inputs[-1], clipped[-1])
    np.testing.assert_array_equal(plan2.states, predict(s0, plan2.inputs, z, 600.0, 0.1))


def test_impossible_bound_fails_as_data(sc: Scenario) -> None:
    s2 = sc.replace(mpc={"u_bounds": [200.0, 201.0], "max_iter": 20})
    plan = FastMpc(s2, build_scene(s2).z_star).solve(np.asarray(s2.target.initial_features))
    assert not plan.success and plan.fallback == "zero"


def test_fast_and_ipopt_agree_on_the_closed_loop(sc: Scenario, cl: ClosedLoop) -> None:
    """Same states, same warm start: relative cost and first inputs within 1e-6.

    The OCP is non-convex: from the saturated early states the two solvers may stop at
    different local minima (measured: one state of 100, k = 2, 4e-4 in cost). There we
    require that the fast back-end, warm-started from IPOPT's plan, reaches IPOPT's point
    (both are KKT points of the same NLP), and that this happens at most twice.
    """
    fast, ipopt = FastMpc(sc, cl.z_star), IpoptMpc(sc, cl.z_star)
    other_minimum = []
    for k, s in enumerate(cl.states):
        a, b = fast.solve(s, warm=cl.warm(k)), ipopt.solve(s, warm=cl.warm(k))
        assert a.success and b.success, (k, a.status, b.status)
        if _agree(a, b):
            continue
        other_minimum.append(k)
        assert _agree(fast.solve(s, warm=b, shift=0), b), k
    assert len(other_minimum) <= 2, other_minimum


def _agree(a: Plan, b: Plan) -> bool:
    rel = abs(a.cost - b.cost) / abs(b.cost)
    return rel <= AGREE and float(np.max(np.abs(a.inputs[0] - b.inputs[0]))) <= AGREE


def test_opti_reference_agrees(sc: Scenario, cl: ClosedLoop) -> None:
    opti = OptiMpc(sc, cl.z_star)
    for k in (10, 50, 99):
        a, b = opti.solve(cl.states[k], warm=cl.warm(k)), cl.plans[k]
        assert a.success and abs(a.cost - b.cost) <= 1e-6 * b.cost


@pytest.mark.parametrize("cls", [FastMpc, IpoptMpc])
def test_deterministic(sc: Scenario, cl: ClosedLoop, cls: type[FastMpc],
                       same_plan: Callable[[Plan, Plan], None]) -> None:
    mpc = cls(sc, cl.z_star)
    same_plan(mpc.solve(cl.states[5], warm=cl.warm(5)), mpc.solve(cl.states[5], warm=cl.warm(5)))


def test_bad_measurement_raises(sc: Scenario, cl: ClosedLoop) -> None:
    mpc = FastMpc(sc, cl.z_star)
    with pytest.raises(ValueError):
        mpc.solve(np.zeros(7))
    bad = np.zeros(8)
    bad[3] = np.nan
    with pytest.raises(ValueError):
        mpc.solve(bad)


def test_known_depth_uses_z(sc: Scenario, cl: ClosedLoop) -> None:
    s2 = sc.replace(mpc={"depth": "known"})
    mpc = FastMpc(s2, cl.z_star)
    s = cl.states[50]
    with pytest.raises(ValueError):
        mpc.solve(s)
    a = mpc.solve(s, z=cl.z_star, warm=cl.warm(50))
    np.testing.assert_allclose(a.inputs, cl.plans[50].inputs, atol=1e-9)
    b = mpc.solve(s, z=2 * cl.z_star, warm=cl.warm(50))
    assert b.success and not np.allclose(b.inputs, a.inputs)


def test_make_mpc(sc: Scenario, cl: ClosedLoop) -> None:
    assert isinstance(make_mpc(sc, cl.z_star), FastMpc)
    m: Mpc = make_mpc(sc.replace(mpc={"backend": "ipopt"}), cl.z_star)
    assert isinstance(m, IpoptMpc) and m.backend == "ipopt"


def test_roll_equals_predict(sc: Scenario, cl: ClosedLoop) -> None:
    mpc = FastMpc(sc, cl.z_star)
    u = cl.plans[3].inputs
    rolled = np.asarray(mpc.ocp.roll(cl.states[7], u.T, cl.z_star)).T
    ref = predict(cl.states[7], u, cl.z_star, sc.camera.focal_px, sc.mpc.dt)
    np.testing.assert_allclose(rolled, ref, rtol=0, atol=1e-9)
