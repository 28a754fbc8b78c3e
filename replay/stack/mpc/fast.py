"""The fast back-end: the OCP (9a)-(9d) condensed (:mod:`replay.stack.mpc.condensed`) and
solved by a compiled Gauss-Newton SQP with a dense dual active-set QP solver
(:mod:`replay.stack.mpc.kernel`), warm-started from the shifted previous plan (primal
only: no duals are kept, so solves are stateless and deterministic).

The compiled SQP stops after ``KERNEL_MAX_ITER`` iterations: near the goal it converges
in 3-5 (the Gauss-Newton Hessian misses only the dynamics' curvature times small
residuals), far from it, with (9d) active, slowly (linear rate about 0.7). Then, and when
it fails, the same NLP in multiple-shooting form (:mod:`replay.stack.mpc.ocp`) goes to
CasADi's ``sqpmethod`` with the ``qrqp`` QP solver (exact Hessian): from the shifted
plan as before (most saturated steps converge from it in a few milliseconds), then, if
that fails, from the compiled SQP's last point (when feasible), from which most of the
others converge; the status then says ``"... (after condensed sqp: iteration
limit)"``. Without a C compiler (or with ``STIBVS_MPC_COMPILE=0``) every solve takes
that path (:attr:`FastMpc.kernel_note` says why), with results that agree to the
tolerance but not bit for bit, except where the compiled path retried from its own SQP's
point: the OCP is nonconvex, and from the other start sqpmethod may reach another local
minimum.

A failed QP does not raise (``error_on_fail`` false in ``qrqp`` and in ``nlpsol``): the
SQP reports it in ``stats['return_status']``. Then the same NLP, from the same initial
guess, goes to IPOPT (the reference back-end's options) before the fallback plan is taken:
the SQP with the exact-penalty slack of the soft (9d) fails on some cold, saturated or
strongly rotated starts (the rotation scenario), and a rescue by the reference solver is
what a deployed controller would do. The status then says "rescued by ipopt after ..."
and the call's time includes every solve.
"""

from __future__ import annotations

import math
from time import perf_counter, process_time

import casadi as ca
import numpy as np

from replay.config.scenario import Scenario
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.kernel import Kernel, KernelResult, load_kernel
from replay.stack.mpc.ocp import VERIFY_TOL, NlpsolMpc, Ocp, Options, check_features, make_plan
from replay.types import F64, Plan

TOL = 1e-8  # primal and dual infeasibility on the scaled NLP (compiled SQP and sqpmethod)
KERNEL_MAX_ITER = 12  # compiled SQP iterations before sqpmethod takes over
STATUS_OK = "condensed sqp: converged"
#: qrqp active-set iterations per QP (its default is 1000). A QP that needs more belongs
#: to an sqpmethod attempt that fails anyway (a saturated step, from the shifted plan), and
#: the cap ends it in milliseconds instead of up to a second, before the retry from the
#: compiled SQP's point. The QPs of the attempts that converge on the shipped scenarios
#: need at most 40 (paper-noisy, step 8): a cap below that changes plans.
QP_MAX_ITER = 50


def fast_options(max_iter: int) -> Options:
    """The ``sqpmethod`` + ``qrqp`` options (also used by the benchmark)."""
    return {
        "qpsol": "qrqp",
        "qpsol_options": {
            "error_on_fail": False, "print_iter": False, "print_header": False,
            "print_info": False, "max_iter": QP_MAX_ITER,
        },
        "max_iter": max_iter, "tol_pr": TOL, "tol_du": TOL,
        "print_header": False, "print_iteration": False, "print_status": False,
        "print_time": False, "error_on_fail": False,
    }


def usable(res: KernelResult) -> bool:
    """A compiled SQP's point is a plan only if finite and within (7)/(9d) (``VERIFY_TOL``);
    the inputs are within (6) by construction (clipped)."""
    return (math.isfinite(res.objective) and res.violation <= VERIFY_TOL
            and bool(np.isfinite(res.v).all()) and bool(np.isfinite(res.states).all()))


class FastMpc(NlpsolMpc):
    """OCP (9a)-(9d) by the compiled condensed SQP, sqpmethod + qrqp behind it."""

    backend = "fast"

    def __init__(self, scenario: Scenario, z_star: F64) -> None:
        super().__init__(scenario, z_star)
        self.kernel: Kernel | None
        self.kernel, self.kernel_note = load_kernel(Condensed(self.ocp))

    def _make_solver(self, ocp: Ocp) -> ca.Function:
        return ca.nlpsol("fast_mpc", "sqpmethod", ocp.nlp, fast_options(self.max_iter))

    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1,
        actuation: F64 | None = None, rates: F64 | None = None,
    ) -> Plan:
        """Solve (9a)-(9d) from the measured ``s`` [px] (and ``z`` [m], known depth)."""
        if self.kernel is None:
            return super().solve(s, z, warm, shift, actuation, rates)
        t0, c0 = perf_counter(), process_time()
        ocp = self.ocp
        sv = check_features(s, ocp.nx)
        zv = ocp.model_params(z, actuation, rates)
        u0 = ocp.shifted_inputs(warm, shift) if warm is not None else ocp.zero_inputs
        res = self.kernel.solve(u0, sv, zv, min(KERNEL_MAX_ITER, self.max_iter), TOL)
        if res.code == 0 and usable(res):
            return self.plan_of(res, sv, t0, c0, STATUS_OK, res.iterations)
        w0 = np.asarray(ocp.guess(sv, u0.T, zv)).reshape(-1)
        retry = None
        if usable(res):
            u_k = res.v[: 6 * ocp.horizon].reshape(-1, 6)
            retry = np.asarray(ocp.guess(sv, u_k.T, zv)).reshape(-1)
        return self._solve_nlp(sv, zv, warm, shift, w0, t0, c0, f"condensed sqp: {res.status}",
                               res.iterations, retry, "the condensed sqp's point")

    def plan_of(self, res: KernelResult, s: F64, t0: float, c0: float, status: str,
                iterations: int, backend: str = "fast") -> Plan:
        """The Plan of a compiled SQP's point (states ``[s; X_1..X_N]``)."""
        ocp = self.ocp
        inputs = res.v[: 6 * ocp.horizon].reshape(-1, 6)
        states = np.empty((res.states.shape[0] + 1, s.size))
        states[0], states[1:] = s, res.states
        return make_plan(ocp, inputs, states, res.objective * ocp.cost_scale, True, status,
                         iterations, t0, c0, "", backend)

    def _rescue_solver(self) -> ca.Function | None:
        if self._rescue is None:
            from replay.stack.mpc.ipopt import ipopt_options

            self._rescue = ca.nlpsol("fast_mpc_rescue", "ipopt", self.ocp.nlp,
                                     ipopt_options(self.max_iter))
        return self._rescue

    _rescue: ca.Function | None = None
