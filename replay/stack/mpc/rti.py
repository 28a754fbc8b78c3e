"""The real-time-iteration back-end (``backend = "rti"``): one SQP iteration per call, as
acados's RTI does, on the same scaled OCP (9a)-(9d) of :mod:`replay.mpc.ocp`.

Per call, from the previous plan shifted by ``shift`` (inputs shifted, the last repeated,
states re-rolled from the measured ``s`` by (5), so the dynamics hold at the
linearisation point): one QP in the step ``dw``, with the Gauss-Newton Hessian (the
objective's, constant: (9a) is quadratic in the scaled variables), the objective's
gradient, and (5) and (9d) linearised, bounds (6), (7) and ``t >= 0`` on ``w + dw``. The
QP data of a point is one CasADi SX function call; the QP is solved by ``qrqp``.

The plan is ``U = U0 + dU`` with the states rolled out by (5) (the linearised gaps are
not exact); it is used only if the QP succeeded and the plan passes the back-ends'
check (:func:`replay.mpc.ocp.verified` on the rolled states). Otherwise, and on the first
call (no previous plan: an iteration from ``U = 0`` is no plan), the call runs the fast
back-end's converged SQP (status ``"sqp (rti: ...)"``). The cost gap to the converged
solve is a figure of ``make bench`` (``mpc_rti_cost_gap``).
"""

from __future__ import annotations

from time import perf_counter, process_time
from typing import Any

import casadi as ca
import numpy as np

from replay.config.scenario import Scenario
from replay.stack.mpc.base import Mpc
from replay.stack.mpc.fast import FastMpc
from replay.stack.mpc.ocp import check_features, make_plan, verified
from replay.types import F64, Plan

QP_SOLVER = "qrqp"
QP_OPTIONS: dict[str, Any] = {"print_iter": False, "print_header": False,
                                 "print_info": False, "error_on_fail": False}


class RtiMpc(Mpc):
    """OCP (9a)-(9d) by one Gauss-Newton SQP iteration per call (module docstring)."""

    backend = "rti"

    def __init__(self, scenario: Scenario, z_star: F64) -> None:
        self.full = FastMpc(scenario, z_star)  # the first call and the rescue
        self.ocp = ocp = self.full.ocp
        x, p, f, g = (ocp.nlp[k] for k in ("x", "p", "f", "g"))
        n, nx = ocp.horizon, ocp.nx
        s, z = ca.SX.sym("s", nx), ca.SX.sym("z", nx // 2)
        u = ca.SX.sym("U", 6, n)
        hess = ca.Function("rti_hess", [x, p], [ca.hessian(f, x)[0]])
        self._h = hess(np.zeros(ocp.n_w), np.zeros(p.numel()))  # constant: (9a) quadratic
        jac_f = ca.Function("rti_jac", [x, p], [ca.gradient(f, x), ca.jacobian(g, x), g])
        g_f = ca.Function("rti_g", [x, p], [g])
        # the QP data at the shifted guess, in one call: (s, U, z) -> w0, grad, jac, g(w0)
        w0 = ocp.guess(s, u, z)
        self._qp_data = ca.Function("rti_qp_data", [s, u, z],
                                    [w0, *jac_f(w0, ca.vertcat(s, z))])
        # the plan of a QP step, in one call: (s, z, w) -> U (clipped to (6)), X rolled by
        # (5), the decision vector of that plan and its constraint values
        w = ca.SX.sym("w", ocp.n_w)
        vm = ca.DM(ocp.v_max)
        uw = ca.reshape(w[: 6 * n], 6, n)
        uc = ca.fmin(ca.fmax(uw, ca.repmat(-vm, 1, n)), ca.repmat(vm, 1, n))
        w_r = ocp.guess(s, uc, z)
        self._plan = ca.Function("rti_plan", [s, z, w],
                                 [uc, ocp.roll(s, uc, z), w_r, g_f(w_r, ca.vertcat(s, z))])
        self._qp = ca.conic("rti_qp", QP_SOLVER, {"h": self._h.sparsity(),
                                               "a": jac_f.sparsity_out(1)}, QP_OPTIONS)
        self._lbx, self._ubx, self._lbg, self._ubg = ocp.bounds_np

    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1
    ) -> Plan:
        """One real-time iteration from ``warm`` shifted (module docstring)."""
        if warm is None:
            return self._rescued(s, z, warm, shift, "no previous plan")
        t0, c0 = perf_counter(), process_time()
        ocp = self.ocp
        sv = check_features(s, ocp.nx)
        zv = ocp.depths(z)
        w0_dm, grad, jac, g0 = self._qp_data(sv, ocp.shifted_inputs(warm, shift).T, zv)
        w0 = np.asarray(w0_dm).reshape(-1)
        gv = np.asarray(g0).reshape(-1)
        sol = self._qp(h=self._h, g=grad, a=jac, lbx=self._lbx - w0, ubx=self._ubx - w0,
                       lba=self._lbg - gv, uba=self._ubg - gv)
        ok = bool(self._qp.stats().get("success", False))
        w = w0 + np.asarray(sol["x"]).reshape(-1)
        if not ok or not np.all(np.isfinite(w)):
            return self._rescued(s, z, warm, shift, "qp failed")
        u_dm, x_dm, wr_dm, gr_dm = self._plan(sv, zv, w)
        w_r = np.asarray(wr_dm).reshape(-1)
        if not verified(ocp, w_r, np.asarray(gr_dm).reshape(-1)):
            return self._rescued(s, z, warm, shift, "not a feasible plan")
        inputs, states = np.asarray(u_dm).T.copy(), np.asarray(x_dm).T.copy()
        cost = ocp.objective(inputs, states)
        return make_plan(ocp, inputs, states, cost, True, "rti", 1, t0, c0, "", self.backend)

    def _rescued(self, s: F64, z: F64 | None, warm: Plan | None, shift: int,
                 why: str) -> Plan:
        """The converged fast solve, marked as the RTI back-end's rescue."""
        plan = self.full.solve(s, z, warm=warm, shift=shift)
        return _with(plan, status=f"sqp (rti: {why}): {plan.status}", backend=self.backend)


def _with(plan: Plan, **changes: Any) -> Plan:
    from dataclasses import replace

    return replace(plan, **changes)
