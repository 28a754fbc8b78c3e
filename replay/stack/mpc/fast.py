"""The fast back-end: the OCP (9a)-(9d) of :mod:`replay.stack.mpc.ocp` through CasADi's
``sqpmethod`` with the ``qrqp`` active-set QP solver (exact Hessian), warm-started from
the shifted previous plan (primal only: no duals are kept, so solves are stateless and
deterministic).

A failed QP does not raise (``error_on_fail`` false in ``qrqp`` and in ``nlpsol``): the
SQP reports it in ``stats['return_status']``. Then the same NLP, from the same initial
guess, goes to IPOPT (the reference back-end's options) before the fallback plan is taken:
the SQP with the exact-penalty slack of the soft (9d) fails on some cold, saturated or
strongly rotated starts (the rotation scenario), and a rescue by the reference solver is
what a deployed controller would do. The status then says "rescued by ipopt after ..."
and the call's time includes both solves.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from replay.stack.mpc.ocp import NlpsolMpc, Ocp

TOL = 1e-8  # sqpmethod tol_pr / tol_du on the scaled NLP (1e-10 costs one more SQP iteration
#             per solve, median 3 against 2, for the same 1e-6 agreement with IPOPT)


def fast_options(max_iter: int) -> dict[str, Any]:
    """The ``sqpmethod`` + ``qrqp`` options (also used by the benchmark)."""
    return {
        "qpsol": "qrqp",
        "qpsol_options": {
            "error_on_fail": False, "print_iter": False, "print_header": False,
            "print_info": False,
        },
        "max_iter": max_iter, "tol_pr": TOL, "tol_du": TOL,
        "print_header": False, "print_iteration": False, "print_status": False,
        "print_time": False, "error_on_fail": False,
    }


class FastMpc(NlpsolMpc):
    """OCP (9a)-(9d) by SQP + qrqp; SX graph built once in the constructor."""

    backend = "fast"

    def _make_solver(self, ocp: Ocp) -> Any:
        return ca.nlpsol("fast_mpc", "sqpmethod", ocp.nlp, fast_options(self.max_iter))

    def _rescue_solver(self) -> Any:
        if self._rescue is None:
            from replay.stack.mpc.ipopt import ipopt_options

            self._rescue = ca.nlpsol("fast_mpc_rescue", "ipopt", self.ocp.nlp,
                                     ipopt_options(self.max_iter))
        return self._rescue

    _rescue: Any = None
