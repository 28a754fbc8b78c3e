"""The reference back-end: the same OCP (9a)-(9d) of :mod:`replay.stack.mpc.ocp` through IPOPT
(``nlpsol('ipopt')``, MUMPS), with a tight tolerance so that it agrees with the fast
back-end, warm-started the same way (primal only).

``bound_relax_factor = 0``: IPOPT's default relaxes every bound by 1e-8 (relative), which
lets the soft-(9d) slack go slightly negative and shifts the cost by ``penalty * 1e-8 *
cost_scale`` (about 1 cost unit here), far above the agreement tolerance.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from replay.stack.mpc.ocp import NlpsolMpc, Ocp

TOL = 1e-10  # IPOPT tol on the scaled NLP
MIN_ITER_LIMIT = 200  # IPOPT needs more iterations than SQP from a saturated start


def ipopt_options(max_iter: int) -> dict[str, Any]:
    """The IPOPT options (also used by the benchmark and the Opti reference)."""
    return {
        "print_time": False,
        "error_on_fail": False,
        "ipopt": {
            "print_level": 0, "sb": "yes", "tol": TOL, "bound_relax_factor": 0.0,
            "max_iter": max(max_iter, MIN_ITER_LIMIT),
        },
    }


class IpoptMpc(NlpsolMpc):
    """OCP (9a)-(9d) by IPOPT; SX graph built once in the constructor."""

    backend = "ipopt"

    def _make_solver(self, ocp: Ocp) -> Any:
        return ca.nlpsol("ipopt_mpc", "ipopt", ocp.nlp, ipopt_options(self.max_iter))
