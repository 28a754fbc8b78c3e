"""The OCP (9a)-(9d) written the way most users write it: ``casadi.Opti`` (MX) with
IPOPT, as do-mpc does. Used only by the benchmark (and a cross-check test).

One ``Opti`` instance is built in the constructor; each solve sets the measurement with
``set_value`` and the initial guess with ``set_initial`` (warm: the shifted previous plan;
cold: ``U = 0``, ``X = s``). The problem is unscaled, as users write it; the IPOPT options
are those of :mod:`replay.stack.mpc.ipopt`. The weights, bounds and the guess/fallback rules
come from :class:`replay.stack.mpc.ocp.Ocp`.
"""

from __future__ import annotations

from time import perf_counter, process_time

import casadi as ca
import numpy as np

from replay.config.scenario import Scenario
from replay.stack.model import nominal_step_sym
from replay.stack.mpc.base import Mpc
from replay.stack.mpc.ipopt import ipopt_options
from replay.stack.mpc.ocp import (
    Ocp,
    Options,
    build_ocp,
    check_features,
    make_plan,
    moved_by,
    split_model_params,
)
from replay.types import F64, Plan


class OptiMpc(Mpc):
    """(9a)-(9d) through ``Opti`` + IPOPT; the shooting nodes X (2n x N+1), U (6 x N)."""

    backend = "opti-ipopt"

    def __init__(self, scenario: Scenario, z_star: F64) -> None:
        self.ocp = build_ocp(scenario, z_star)
        self.opti, self.x, self.u, self.t, self.s0, self.z = _build(self.ocp, scenario)

    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1,
        actuation: F64 | None = None, rates: F64 | None = None,
    ) -> Plan:
        """Solve from ``s`` [px]; never raises for a failed solve (fallback as in ocp)."""
        t0, c0 = perf_counter(), process_time()
        ocp, opti = self.ocp, self.opti
        sv = check_features(s, ocp.nx)
        zv = ocp.model_params(z, actuation, rates)
        u0, x0 = ocp.initial_guess(sv, zv, warm, shift)
        opti.set_value(self.s0, sv)
        opti.set_value(self.z, zv)
        opti.set_initial(self.x, x0.T)
        opti.set_initial(self.u, u0.T)
        if self.t is not None:
            opti.set_initial(self.t, max(0.0, ocp.terminal_value(x0) - ocp.alpha_ef))
        try:
            sol = opti.solve()
            stats = sol.stats()
            inputs = np.asarray(sol.value(self.u)).reshape(6, -1).T
            states = np.asarray(sol.value(self.x)).reshape(ocp.nx, -1).T
            ok = bool(stats["success"]) and bool(np.all(np.isfinite(inputs)))
        except RuntimeError:
            stats, ok = dict(opti.stats()), False
        fallback = ""
        if ok:
            cost = float(sol.value(opti.f))
        else:
            inputs, states, fallback = ocp.fallback(sv, zv, warm, shift)
            cost = ocp.objective(inputs, states)
        return make_plan(ocp, inputs, states, cost, ok, str(stats.get("return_status", "")),
                         int(stats.get("iter_count", -1)), t0, c0, fallback, self.backend)


def _build(ocp: Ocp, sc: Scenario
           ) -> tuple[ca.Opti, ca.MX, ca.MX, ca.MX | None, ca.MX, ca.MX]:
    m, n = sc.mpc, ocp.horizon
    opti = ca.Opti()
    x, u = opti.variable(ocp.nx, n + 1), opti.variable(6, n)
    s0, z = opti.parameter(ocp.nx), opti.parameter(ocp.nz)
    _, depths, mm, rr = split_model_params(z, ocp.nx, ocp.actuation, ocp.rate_rows)
    moved = moved_by(mm, u)  # the plant's map M: u's columns moved by it
    if rr is not None:  # the joint rates of every input within their limits
        lim = np.tile(ocp.rate_limit, n)
        opti.subject_to(opti.bounded(-lim, ca.vec(ca.mtimes(rr, u)), lim))
    r = ca.DM(ocp.r_diag)
    cost = ca.MX(0)
    opti.subject_to(x[:, 0] == s0)
    for j in range(n):
        e = x[:, j] - ocp.s_star
        cost += ocp.q * ca.dot(e, e) + ca.dot(r * u[:, j], u[:, j])
        opti.subject_to(x[:, j + 1] == nominal_step_sym(x[:, j], moved[:, j], depths, ocp.lam,
                                                           ocp.dt))
        opti.subject_to(opti.bounded(-ocp.v_max, u[:, j], ocp.v_max))
        opti.subject_to(opti.bounded(ocp.x_lo, x[:, j + 1], ocp.x_hi))
    e_n = x[:, n] - ocp.s_star
    big_e = ocp.p * ca.dot(e_n, e_n)
    cost += big_e
    t = None
    if ocp.terminal == "soft":
        t = opti.variable()
        opti.subject_to(t >= 0)
        opti.subject_to(big_e <= ocp.alpha_ef + t)
        cost += ocp.penalty * t
    elif ocp.terminal == "hard":
        opti.subject_to(big_e <= ocp.alpha_ef)
    opti.minimize(cost)
    opti.solver("ipopt", *_split(ipopt_options(m.max_iter)))
    return opti, x, u, t, s0, z


def _split(opts: Options) -> tuple[Options, Options]:
    """nlpsol-style options to Opti's (plugin options, solver options)."""
    plugin = {k: v for k, v in opts.items() if k != "ipopt"}
    sub = opts["ipopt"]
    if not isinstance(sub, dict):
        raise TypeError(f"the 'ipopt' options are a {type(sub).__name__}, not a table")
    return plugin, dict(sub)
