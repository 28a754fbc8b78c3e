"""The real-time-iteration back-end (``backend = "rti"``): one SQP iteration per call, as
acados's RTI does, on the condensed OCP (9a)-(9d) of :mod:`replay.stack.mpc.condensed`.

Per call, from the previous plan shifted by ``shift`` (inputs shifted, the last repeated,
clipped to (6); the states are (5) rolled from the measured ``s``, so the dynamics hold
at the linearisation point): one QP in the step of the inputs and the (9d) slack, with
the Gauss-Newton Hessian of (9a), its exact gradient, (7) and (9d) linearised, (6) and
``t >= 0`` on the new point; one call of the compiled kernel
(:mod:`replay.stack.mpc.kernel`), the fast back-end's, with ``rti`` set.

The plan is ``U = U0 + dU`` (clipped to (6)) with the states rolled out by (5); it is used
only if the QP succeeded and the rolled plan satisfies (7) and (9d) within ``VERIFY_TOL``.
Otherwise, on the first call (no previous plan: an iteration from ``U = 0`` is no plan),
and when there is no compiled kernel (no C compiler), the call runs the fast back-end's
converged solve (status ``"sqp (rti: ...)"``). The cost gap to the converged solve is a
figure of ``make bench`` (``mpc_rti_cost_gap``).
"""

from __future__ import annotations

from dataclasses import replace
from time import perf_counter, process_time

from replay.config.scenario import Scenario
from replay.stack.mpc.base import Mpc
from replay.stack.mpc.fast import TOL, FastMpc, usable
from replay.stack.mpc.ocp import check_features
from replay.types import F64, Plan


class RtiMpc(Mpc):
    """OCP (9a)-(9d) by one Gauss-Newton SQP iteration per call (module docstring)."""

    backend = "rti"

    def __init__(self, scenario: Scenario, z_star: F64) -> None:
        self.full = FastMpc(scenario, z_star)  # the first call and the rescue
        self.ocp = self.full.ocp

    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1,
        actuation: F64 | None = None, rates: F64 | None = None,
    ) -> Plan:
        """One real-time iteration from ``warm`` shifted (module docstring)."""
        kernel = self.full.kernel
        if warm is None:
            return self._rescued(s, z, warm, shift, (actuation, rates), "no previous plan")
        if kernel is None:
            return self._rescued(s, z, warm, shift, (actuation, rates),
                                 f"no compiled kernel: {self.full.kernel_note}")
        t0, c0 = perf_counter(), process_time()
        ocp = self.ocp
        sv = check_features(s, ocp.nx)
        zv = ocp.model_params(z, actuation, rates)
        res = kernel.solve(ocp.shifted_inputs(warm, shift), sv, zv, 1, TOL, rti=True)
        if res.code != 0:
            return self._rescued(s, z, warm, shift, (actuation, rates), f"qp failed: {res.status}")
        if not usable(res):
            return self._rescued(s, z, warm, shift, (actuation, rates), "not a feasible plan")
        return self.full.plan_of(res, sv, t0, c0, "rti", 1, self.backend)

    def _rescued(self, s: F64, z: F64 | None, warm: Plan | None, shift: int,
                 maps: tuple[F64 | None, F64 | None], why: str) -> Plan:
        """The converged fast solve, marked as the RTI back-end's rescue; ``maps``: the
        actuation and joint-rate maps."""
        plan = self.full.solve(s, z, warm=warm, shift=shift, actuation=maps[0], rates=maps[1])
        return replace(plan, status=f"sqp (rti: {why}): {plan.status}", backend=self.backend)
