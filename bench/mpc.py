"""MPC benchmark: the whole ``solve`` call [ms] over the states of the 100-step paper
closed loop (:func:`replay.stack.mpc.closed_loop_states.closed_loop`), warm-started from the
loop's previous plan (shift 1), each state solved ``REPEATS`` times per back-end.

Rows: ``mpc_fast_p50_ms``, ``mpc_fast_p95_ms`` (FastMpc; the unit says whether its
compiled kernel was built or why not), ``mpc_rti_p50_ms`` (RtiMpc, one SQP iteration per
call) and ``mpc_rti_cost_gap_median`` / ``_max`` (its relative cost above the converged
fast solve from the same warm plan), ``mpc_ipopt_p50_ms`` (IpoptMpc
at its own tolerance), ``mpc_ipopt_same_tol_p50_ms`` (the same back-end with IPOPT's
``tol`` set to the fast back-end's SQP tolerance), ``mpc_opti_ipopt_p50_ms`` (Opti +
IPOPT, warm), ``mpc_opti_ipopt_cold_p50_ms`` (the same Opti instance, initial guess ``U =
0, X = s``). ``mpc_speedup`` = same-tolerance IPOPT p50 over fast p50 [x]: both back-ends
solve the same scaled NLP of :mod:`replay.stack.mpc.ocp` (the fast one condensed,
:mod:`replay.stack.mpc.condensed`) at the same tolerance from the same warm start;
``mpc_same_optimum_fraction`` is the fraction of the states where they reach the same
optimum (relative cost <= 1e-6), ``mpc_cost_rel_diff_median`` the median
relative cost difference. The IPOPT rows run the loop once (they are slow, and steady).

``mpc_casadi_codegen_p50_ms``: the fast back-end with CasADi's generated ``sqpmethod`` +
``qrqp`` in its compiled kernel's place (``bench/mpc_codegen.py``: the kernel's condensed
NLP, Gauss-Newton Hessian, warm start, iteration limit and tolerance), the same call over
the same states; ``mpc_casadi_codegen_factor`` its p50 over the fast p50 [x];
``mpc_casadi_codegen_call_factor`` the same ratio for the bare solver calls (the
generated function against ``Kernel.solve``, from the same inputs, nothing else timed);
``mpc_casadi_codegen_plan_max_diff`` the largest difference of a plan's inputs to the fast
back-end's over the states [m/s, rad/s], its unit the number of states whose plans agree
(inputs within ``CODEGEN_AGREE``, relative cost within ``CODEGEN_AGREE``). The
``_shooting`` rows: the same for the generated solver of the multiple-shooting NLP
(exact Hessian, the form ``qrqp`` is written for).
"""

from __future__ import annotations

from time import perf_counter
from typing import Any

import casadi as ca
import numpy as np

from bench.mpc_codegen import CodegenMpc
from replay.stack.mpc import FastMpc, IpoptMpc, Mpc, RtiMpc
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario
from replay.stack.mpc.fast import KERNEL_MAX_ITER
from replay.stack.mpc.fast import TOL as FAST_TOL
from replay.stack.mpc.ipopt import ipopt_options
from replay.stack.mpc.kernel import Kernel
from replay.stack.mpc.ocp import Ocp
from replay.stack.mpc.opti_reference import OptiMpc
from replay.types import Plan

REPEATS = 5
SAME_OPTIMUM = 1e-6  # relative cost
CODEGEN_AGREE = 1e-6  # inputs [m/s, rad/s] and relative cost: the fast vs ipopt tolerance


class IpoptSameTol(IpoptMpc):
    """The reference back-end with IPOPT's ``tol`` at the fast back-end's SQP tolerance."""

    def _make_solver(self, ocp: Ocp) -> Any:
        opts = ipopt_options(self.max_iter)
        opts["ipopt"]["tol"] = FAST_TOL
        return ca.nlpsol("ipopt_same_tol", "ipopt", ocp.nlp, opts)


def _plans(mpc: Mpc, cl: ClosedLoop, repeats: int) -> list[list[Plan]]:
    """``repeats`` passes over the closed loop's states, each warm from the loop's plan."""
    return [[mpc.solve(s, warm=cl.warm(k)) for k, s in enumerate(cl.states)]
            for _ in range(repeats)]


def _times(mpc: Mpc, cl: ClosedLoop, repeats: int, warm: bool = True) -> list[float]:
    out: list[float] = []
    for _ in range(repeats):
        for k, s in enumerate(cl.states):
            out.append(mpc.solve(s, warm=cl.warm(k) if warm else None).solve_ms)
    return out


def _ms(passes: list[list[Plan]]) -> list[float]:
    return [p.solve_ms for one in passes for p in one]


def _rel(a: list[Plan], b: list[Plan]) -> list[float]:
    """Relative cost of ``a`` above ``b``, state by state."""
    return [(x.cost - y.cost) / abs(y.cost) for x, y in zip(a, b, strict=True)]


def _row(name: str, value: float, unit: str = "ms") -> dict[str, Any]:
    return {"name": name, "value": float(value), "unit": unit}


def _call_ms(kernel: Kernel | None, mpc: FastMpc, cl: ClosedLoop, repeats: int) -> list[float]:
    """The bare solver call (``Kernel.solve`` or its generated stand-in) [ms], per state,
    from the warm start ``FastMpc.solve`` gives it."""
    if kernel is None:
        return [float("nan")]
    ocp, out = mpc.ocp, []
    for _ in range(repeats):
        for k, s in enumerate(cl.states):
            warm = cl.warm(k)
            u0 = ocp.shifted_inputs(warm, 1) if warm is not None else ocp.zero_inputs
            t0 = perf_counter()
            kernel.solve(u0, s, cl.z_star, KERNEL_MAX_ITER, FAST_TOL)
            out.append((perf_counter() - t0) * 1e3)
    return out


def _codegen_rows(formulation: str, cl: ClosedLoop, fast_mpc: FastMpc,
                  fast: list[list[Plan]]) -> list[dict[str, Any]]:
    """The rows of CasADi's generated solver of ``formulation`` (module docstring)."""
    tag = "" if formulation == "condensed" else f"_{formulation}"
    mpc = CodegenMpc(cl.scenario, cl.z_star, formulation)
    plans = _plans(mpc, cl, REPEATS)
    c50, f50 = float(np.median(_ms(plans))), float(np.median(_ms(fast)))
    call = float(np.median(_call_ms(mpc.kernel, mpc, cl, REPEATS)))
    call_fast = float(np.median(_call_ms(fast_mpc.kernel, fast_mpc, cl, REPEATS)))
    diff = [float(np.max(np.abs(a.inputs - b.inputs))) for a, b in zip(plans[0], fast[0],
                                                                        strict=True)]
    rel = np.abs(_rel(plans[0], fast[0]))
    agree = int(np.sum((np.array(diff) <= CODEGEN_AGREE) & (rel <= CODEGEN_AGREE)))
    what = ("the kernel's condensed NLP and Gauss-Newton Hessian" if not tag
            else "the multiple-shooting NLP, exact Hessian")
    return [
        _row(f"mpc_casadi_codegen{tag}_p50_ms", c50,
             f"ms (generated sqpmethod + qrqp, {what}: {mpc.kernel_note})"),
        _row(f"mpc_casadi_codegen{tag}_factor", c50 / f50, "x (generated / fast, the solve call)"),
        _row(f"mpc_casadi_codegen{tag}_call_factor", call / call_fast,
             f"x (generated / kernel, bare calls: {call:.3f} / {call_fast:.3f} ms)"),
        _row(f"mpc_casadi_codegen{tag}_plan_max_diff", max(diff),
             f"m/s, rad/s (largest input difference to fast; {agree} of {len(diff)} plans "
             f"agree within {CODEGEN_AGREE:g}, relative cost max {float(np.max(rel)):.1e})"),
    ]


def bench_mpc() -> list[dict[str, Any]]:
    """Measure the rows of the module docstring."""
    cl = closed_loop(paper_scenario())
    fast_mpc = FastMpc(cl.scenario, cl.z_star)
    fast = _plans(fast_mpc, cl, REPEATS)
    rti = _plans(RtiMpc(cl.scenario, cl.z_star), cl, REPEATS)
    ipopt = _times(IpoptMpc(cl.scenario, cl.z_star), cl, 1)
    same = _plans(IpoptSameTol(cl.scenario, cl.z_star), cl, 1)
    opti_mpc = OptiMpc(cl.scenario, cl.z_star)
    opti = _times(opti_mpc, cl, 1)
    opti_cold = _times(opti_mpc, cl, 1, warm=False)
    f50 = float(np.median(_ms(fast)))
    s50 = float(np.median(_ms(same)))
    diff = np.abs(_rel(same[0], fast[0]))
    gap = np.array(_rel(rti[0], fast[0])[1:])  # state 0: no previous plan, the full solve
    n = len(cl.states)
    return [
        _row("mpc_fast_p50_ms", f50, f"ms (condensed SQP: {fast_mpc.kernel_note})"),
        _row("mpc_fast_p95_ms", float(np.percentile(_ms(fast), 95))),
        _row("mpc_rti_p50_ms", float(np.median([p.solve_ms for one in rti for p in one[1:]])),
             "ms (one SQP iteration per call, warm)"),
        _row("mpc_rti_cost_gap_median", float(np.median(gap)), "relative (above converged)"),
        _row("mpc_rti_cost_gap_max", float(np.max(gap)), "relative (above converged)"),
        _row("mpc_ipopt_p50_ms", float(np.median(ipopt))),
        _row("mpc_ipopt_same_tol_p50_ms", s50, f"ms (IPOPT tol {FAST_TOL:g}, as the SQP)"),
        _row("mpc_opti_ipopt_p50_ms", float(np.median(opti))),
        _row("mpc_opti_ipopt_cold_p50_ms", float(np.median(opti_cold))),
        _row("mpc_speedup", s50 / f50, "x (IPOPT / fast, same NLP and tolerance)"),
        _row("mpc_same_optimum_fraction", float(np.mean(diff <= SAME_OPTIMUM)),
             f"of {n} states (relative cost <= {SAME_OPTIMUM:g})"),
        _row("mpc_cost_rel_diff_median", float(np.median(diff)), "relative (IPOPT vs fast)"),
        *_codegen_rows("condensed", cl, fast_mpc, fast),
        *_codegen_rows("shooting", cl, fast_mpc, fast),
    ]


if __name__ == "__main__":
    for r in bench_mpc():
        print(f"{r['name']:32s} {r['value']:10.3f} {r['unit']}")
