"""The OCP (9a)-(9d) condensed: the states eliminated by rolling (5) out, for the compiled
Gauss-Newton SQP of :mod:`replay.stack.mpc.kernel` (``sqp_kernel.c``).

Decision vector ``v = [U_0 .. U_{N-1}; t]`` (``t``, soft terminal only, as in
:mod:`replay.stack.mpc.ocp`); ``X_j(U)`` is (5) rolled from the measured ``s``. The
objective is the scaled (9a) of the multiple-shooting NLP written as least squares,
``f = (q|e_0|^2 + |r(U)|^2 + U'RU) / COST_SCALE + penalty t`` with the state residuals
``r = [sqrt(q) e_1..e_{N-1}; sqrt(p) e_N]``, ``e_j = X_j - s*``. Constraints: (6) and
``t >= 0`` as bounds on ``v``; (7) on ``(X_j - s*) / STATE_SCALE_PX`` and (9d) (with the
slack) as rows ``g(v)``, scaled exactly as the NLP's bounds.

One SQP iteration at ``v``: ``r``, ``dr/dU``, ``diag R``, ``g`` and ``dg/dv`` (one
function); the QP has the Gauss-Newton Hessian ``2 (J'J + R) / COST_SCALE`` (positive
definite: R > 0; the slack gets the curvature ``T_CURVATURE``, far too small to move ``t``
off its lower bound, so the QP's solution is that of the unregularised one) and the exact
gradient. A fixed point of the iteration is a KKT point of the NLP (the Hessian only
shapes the step). The SQP stops, as ``sqpmethod`` does, when the primal infeasibility and
the dual infeasibility (with the last QP's multipliers) are below ``tol``; steps are
damped by a backtracking line search on the L1 merit function. The real-time iteration
is one full step of the same SQP. Both start and end at a feasible point of the bounds:
``U`` clipped to (6), ``t = max(0, E - alpha_Ef)`` (scaled).

The scenario's numbers enter the functions as a parameter vector ``k``
(:meth:`Condensed.constants`), so the compiled code depends only on the structure
(:attr:`Condensed.shape`: ``N``, the number of points, the terminal mode) and is shared by
every scenario of that shape.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from replay.stack.model import nominal_step_sym
from replay.stack.mpc.ocp import (
    STATE_SCALE_PX,
    Ocp,
    model_param_sym,
    moved_by,
    split_model_params,
)
from replay.types import F64

T_CURVATURE = 1e-9  # QP Hessian entry of the soft-(9d) slack (scaled units)


class Condensed:
    """The condensed OCP of one :class:`Ocp` (module docstring): functions and bounds."""

    def __init__(self, ocp: Ocp) -> None:
        self.ocp = ocp
        n, nx = ocp.horizon, ocp.nx
        self.nu = 6 * n
        self.nx_all = n * nx
        self.soft = ocp.terminal == "soft"
        self.nv = self.nu + (1 if self.soft else 0)
        self.nr = n * nx  # the state residuals
        self.ng = n * nx + (0 if ocp.terminal == "none" else 1) + n * ocp.rate_rows
        self.k = self.constants()
        self.lbx, self.ubx, self.lbg, self.ubg = self._bounds()
        #: ``[2 / COST_SCALE, penalty, T_CURVATURE]``, the kernel's scalars
        self.scal = np.array([2.0 / ocp.cost_scale, ocp.penalty, T_CURVATURE])
        self._functions: tuple[ca.Function, ca.Function] | None = None

    @property
    def shape(self) -> tuple[int | str, ...]:
        """What the functions' code depends on: horizon, features, terminal mode (and the
        actuation model, when it is the plant's map; the joint-rate rows, when there are)."""
        o = self.ocp
        out: tuple[int | str, ...] = (o.horizon, o.nx, o.terminal)
        if o.actuation == "plant":
            out += (o.actuation,)
        return out + (("rates", o.rate_rows) if o.rate_rows else ())

    def functions(self) -> tuple[ca.Function, ca.Function]:
        """``lin: (v, s, zm, k) -> [r; vec(dr/dU); diag R; g; vec(dg/dv)]`` (column-major)
        and ``fg: (v, s, zm, k) -> [f; g; X_1; ..; X_N]`` (``zm``: the model parameters,
        :meth:`Ocp.model_params`), built on first use (only a kernel build needs them)."""
        if self._functions is None:
            nx = self.ocp.nx
            v = ca.SX.sym("v", self.nv)
            s = ca.SX.sym("s", nx)
            z = model_param_sym(nx, self.ocp.actuation, self.ocp.rate_rows).zm
            k = ca.SX.sym("k", nx + 13)
            r, hu, g, f, xs = _residuals_and_rows(self.ocp, v, s, z, k)
            if (r.numel(), g.numel()) != (self.nr, self.ng):
                raise RuntimeError(f"condensed OCP sizes {r.numel()}, {g.numel()} != "
                                   f"{self.nr}, {self.ng}")
            lin = ca.vertcat(r, ca.vec(ca.densify(ca.jacobian(r, v[: self.nu]))), hu, g,
                             ca.vec(ca.densify(ca.jacobian(g, v))))
            self._functions = (ca.Function("condensed_lin", [v, s, z, k], [lin]),
                               ca.Function("condensed_fg", [v, s, z, k],
                                           [ca.vertcat(f, g, xs)]))
        return self._functions

    def constants(self) -> F64:
        """``k = [s* (2n); sqrt(q); sqrt(r) (6); sqrt(p); p; lambda; dt; 1/COST_SCALE;
        penalty]``."""
        o = self.ocp
        return np.concatenate([o.s_star, [np.sqrt(o.q)], np.sqrt(o.r_diag), [np.sqrt(o.p), o.p,
                               o.lam, o.dt, 1.0 / o.cost_scale, o.penalty]])

    def _bounds(self) -> tuple[F64, F64, F64, F64]:
        ocp, n = self.ocp, self.ocp.horizon
        lbx, ubx = np.tile(-ocp.v_max, n), np.tile(ocp.v_max, n)
        lbg = np.append(np.tile((ocp.x_lo - ocp.s_star) / STATE_SCALE_PX, n),
                        np.tile(-ocp.rate_limit, n))
        ubg = np.append(np.tile((ocp.x_hi - ocp.s_star) / STATE_SCALE_PX, n),
                        np.tile(ocp.rate_limit, n))
        if self.soft:
            lbx, ubx = np.append(lbx, 0.0), np.append(ubx, np.inf)
        if ocp.terminal != "none":
            lbg = np.append(lbg, -np.inf)
            ubg = np.append(ubg, ocp.alpha_ef / ocp.cost_scale)
        return lbx, ubx, lbg, ubg


def _residuals_and_rows(ocp: Ocp, v: ca.SX, s: ca.SX, zm: ca.SX,
                        k: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """``r(U)``, ``diag R`` over U, ``g(v)``, ``f(v)`` and ``[X_1; ..; X_N]`` of the module
    docstring, the numbers from ``k``, the model's from ``zm``."""
    n, nx = ocp.horizon, ocp.nx
    _, z, mm, rr = split_model_params(zm, nx, ocp.actuation, ocp.rate_rows)
    s_star, sq_q, sq_r = k[:nx], k[nx], k[nx + 1 : nx + 7]
    sq_p, p, lam, dt, inv_cs, pen = (k[nx + 7 + i] for i in range(6))
    x = s
    res, rows, xs = [], [], []
    for j in range(n):
        if j > 0:
            res.append(sq_q * (x - s_star))
        x = nominal_step_sym(x, moved_by(mm, v[6 * j : 6 * j + 6]), z, lam, dt)
        rows.append((x - s_star) / STATE_SCALE_PX)
        xs.append(x)
    if rr is not None:  # the joint rates, before (9d)'s row (the kernel takes it as last)
        rows += [ca.mtimes(rr, v[6 * j : 6 * j + 6]) for j in range(n)]
    e_n = x - s_star
    res.append(sq_p * e_n)
    r = ca.vertcat(*res)
    hu = ca.repmat(sq_r * sq_r, n, 1)
    u = v[: 6 * n]
    e0 = s - s_star
    f = (sq_q * sq_q * ca.dot(e0, e0) + ca.dot(r, r) + ca.dot(hu * u, u)) * inv_cs
    big_e = p * ca.dot(e_n, e_n)
    if ocp.terminal == "soft":
        f += pen * v[-1]
        rows.append(big_e * inv_cs - v[-1])
    elif ocp.terminal == "hard":
        rows.append(big_e * inv_cs)
    return r, hu, ca.vertcat(*rows), f, ca.vertcat(*xs)
