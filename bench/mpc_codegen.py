"""CasADi's generated SQP for the OCP (9a)-(9d): the benchmark's comparison for the
hand-written kernel (:mod:`replay.stack.mpc.kernel`, ``sqp_kernel.c``).

Two formulations, one method (``nlpsol`` with ``sqpmethod`` and the QP solver ``qrqp``):

- ``"condensed"``, the kernel's problem, built from the kernel's own functions
  (:meth:`replay.stack.mpc.condensed.Condensed.functions`): ``v = [U; t]``, the objective
  and the rows (7), (9d) from ``condensed_fg``, the bounds of
  :class:`~replay.stack.mpc.condensed.Condensed`, and the kernel's Gauss-Newton Hessian
  as ``hess_lag`` (``2 / COST_SCALE (J'J + diag R + lam_e J_N'J_N)`` on U from
  ``condensed_lin``, ``lam_e`` the (9d) row's multiplier, ``T_CURVATURE`` on the slack),
  a backtracking line search on the L1 merit function (halving, Armijo 1e-4, at most 12
  steps), the kernel's QP iteration limit. The same iterates as the kernel up to the QP
  solver (``qrqp``'s sparse QR of the KKT system in place of the kernel's dense
  Goldfarb-Idnani method).
- ``"shooting"``, the multiple-shooting NLP of :mod:`replay.stack.mpc.ocp` (sparse: the
  form ``qrqp`` is written for) with its exact Hessian and the options of the fast
  back-end's ``sqpmethod`` (:func:`replay.stack.mpc.fast.fast_options`), started from
  ``Ocp.initial_w`` (the states rolled from the warm inputs).

Both run the kernel's iteration limit and tolerance (``tol_pr = tol_du``) from the same
inputs, start and end as the kernel does (``U`` clipped to (6), the smallest feasible
slack of the soft (9d), the states rolled by (5)); no duals are carried over.

One MX function (:func:`solver_function`) holds the start point, the ``nlpsol`` call,
the convergence test, the end point, its states, objective and largest row violation:
the generated ``sqpmethod`` reports no status (a failed QP does not stop it, the
iteration limit returns like a success), so a solve counts as converged only if its
returned point and multipliers pass the SQP's own test (primal and dual infeasibility
at most ``tol``). ``CodeGenerator`` writes it and everything it calls as one C file,
compiled with the system C compiler into the cache (:mod:`replay.stack.native`); nothing
of it is committed.

:class:`CodegenMpc` is :class:`~replay.stack.mpc.fast.FastMpc` with the generated solver
in the kernel's place (:class:`GeneratedSqp` answers the kernel's ``solve``), so the
warm start, the fallback to the multiple-shooting ``sqpmethod`` and the Plan are the
fast back-end's, and ``make bench`` times both on the same call.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from replay.config.scenario import Scenario
from replay.stack.mpc.condensed import T_CURVATURE, Condensed
from replay.stack.mpc.fast import KERNEL_MAX_ITER, TOL, FastMpc, fast_options
from replay.stack.mpc.kernel import Kernel, KernelResult
from replay.stack.mpc.ocp import Options
from replay.stack.native import digest, load_library
from replay.types import F64

FORMULATIONS = ("condensed", "shooting")
#: one C file (the SX functions of f, g, their derivatives and the Hessian, CasADi's
#: sqpmethod and qrqp): -O1, as the kernel's generated functions (docs/mpc-solver.md)
OPT = "-O1"
QP_MAX_ITER = 200  # qrqp active-set iterations per QP: the kernel's QP_MAX_ITER
LS_MAX_ITER = 12  # backtracking steps: the kernel's MAX_BACKTRACK
LS_BETA = 0.5  # step factor of the backtracking: the kernel halves
LS_ARMIJO = 1e-4  # the kernel's ARMIJO

#: ``x0(u, s, z)``: a solver's initial point from the clipped inputs
Start = Callable[[ca.MX, ca.MX, ca.MX], ca.MX]


def condensed_options(max_iter: int, tol: float) -> Options:
    """The fast back-end's ``sqpmethod`` + ``qrqp`` options with the kernel's line search,
    QP iteration limit and ``tol`` (module docstring); ``hess_lag`` is added by
    :func:`condensed_solver` (a Function is no plain data)."""
    opts = fast_options(max_iter)
    qp = opts["qpsol_options"]
    if isinstance(qp, dict):
        qp["max_iter"] = QP_MAX_ITER
    return opts | {"tol_pr": tol, "tol_du": tol, "max_iter_ls": LS_MAX_ITER, "beta": LS_BETA,
                   "c1": LS_ARMIJO}


def gauss_newton_hessian(cond: Condensed) -> ca.Function:
    """``(x, p, lam_f, lam_g) -> H``: the kernel's Gauss-Newton Hessian of the Lagrangian
    (``build_qp`` of ``sqp_kernel.c``), ``p = [s; z]``; ``J'J`` is a product of numbers
    (MX), not expanded into expressions."""
    lin, _ = cond.functions()
    nv, nu, nr, ng, nx = cond.nv, cond.nu, cond.nr, cond.ng, cond.ocp.nx
    v, p = ca.MX.sym("x", nv), ca.MX.sym("p", nx + nx // 2)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", ng)
    out = lin(v, p[:nx], p[nx:], cond.k)
    jac = ca.reshape(out[nr : nr + nr * nu], nr, nu)
    hu = out[nr + nr * nu : nr + nr * nu + nu]
    huu = lam_f * (ca.mtimes(jac.T, jac) + ca.diag(hu))
    if cond.ocp.terminal != "none":  # the (9d) row's curvature, weighted by its multiplier
        jn = jac[nr - nx :, :]
        huu += ca.fmax(lam_g[ng - 1], 0) * ca.mtimes(jn.T, jn)
    hess = (2.0 / cond.ocp.cost_scale) * huu
    if cond.soft:
        hess = ca.diagcat(hess, ca.MX(T_CURVATURE))
    return ca.Function("nlp_hess_l", [v, p, lam_f, lam_g], [ca.densify(hess)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def condensed_solver(cond: Condensed, max_iter: int,
                     tol: float) -> tuple[ca.Function, Start, tuple[F64, ...]]:
    """``sqpmethod`` on the condensed NLP (``p = [s; z]``), its start (the kernel's: the
    smallest feasible slack) and its bounds ``lbx, ubx, lbg, ubg``."""
    _, fg = cond.functions()
    nx = cond.ocp.nx
    v, p = ca.SX.sym("v", cond.nv), ca.SX.sym("p", nx + nx // 2)
    out = fg(v, p[:nx], p[nx:], cond.k)
    nlp = {"x": v, "p": p, "f": out[0], "g": out[1 : 1 + cond.ng]}
    opts: dict[str, Any] = dict(condensed_options(max_iter, tol))
    opts["hess_lag"] = gauss_newton_hessian(cond)
    solver = ca.nlpsol("casadi_sqp_condensed", "sqpmethod", nlp, opts)
    return solver, lambda u, s, z: feasible_point(cond, u, s, z), (
        cond.lbx, cond.ubx, cond.lbg, cond.ubg)


def shooting_solver(cond: Condensed, max_iter: int,
                    tol: float) -> tuple[ca.Function, Start, tuple[F64, ...]]:
    """``sqpmethod`` on the multiple-shooting NLP of :mod:`replay.stack.mpc.ocp`, its start
    (``Ocp.guess``) and its bounds."""
    ocp = cond.ocp
    solver = ca.nlpsol("casadi_sqp_shooting", "sqpmethod", ocp.nlp, fast_options(max_iter))

    def start(u: ca.MX, s: ca.MX, z: ca.MX) -> ca.MX:
        return ocp.guess(s, ca.reshape(u, 6, ocp.horizon), z)

    return solver, start, ocp.bounds_np


def feasible_point(cond: Condensed, u: ca.MX, s: ca.MX, z: ca.MX) -> ca.MX:
    """The kernel's ``feasible_point``: ``v = [U; t]`` from inputs within (6), with the
    smallest feasible slack of the soft (9d)."""
    if not cond.soft:
        return u
    _, fg = cond.functions()
    e = fg(ca.vertcat(u, 0), s, z, cond.k)[cond.ng]  # the (9d) row at t = 0
    return ca.vertcat(u, ca.fmax(0, e - cond.ubg[-1]))


def solver_function(cond: Condensed, formulation: str, max_iter: int,
                    tol: float) -> ca.Function:
    """``(u0, s, z) -> (v, X, [f, violation, converged])``: the solve from the inputs
    ``u0`` (module docstring), the results as the kernel's."""
    make = {"condensed": condensed_solver, "shooting": shooting_solver}.get(formulation)
    if make is None:
        raise ValueError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    solver, start, (lbx, ubx, lbg, ubg) = make(cond, max_iter, tol)
    _, fg = cond.functions()
    nu, ng, nx = cond.nu, cond.ng, cond.ocp.nx
    u0, s, z = ca.MX.sym("u0", nu), ca.MX.sym("s", nx), ca.MX.sym("z", nx // 2)
    p = ca.vertcat(s, z)
    u = ca.fmin(ca.fmax(u0, cond.lbx[:nu]), cond.ubx[:nu])
    sol = solver(x0=start(u, s, z), p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    x = sol["x"]
    # the SQP's convergence test at the returned point, with the solver's own derivatives
    f_gf_g_jg = solver.get_function("nlp_jac_fg")(x, p)
    g = f_gf_g_jg[2]
    du = ca.norm_inf(f_gf_g_jg[1] + ca.mtimes(f_gf_g_jg[3].T, sol["lam_g"]) + sol["lam_x"])
    pr = ca.mmax(ca.vertcat(lbx - x, x - ubx, lbg - g, g - ubg, 0))
    converged = ca.logic_and(pr <= tol, du <= tol)
    v = feasible_point(cond, ca.fmin(ca.fmax(x[:nu], cond.lbx[:nu]), cond.ubx[:nu]), s, z)
    end = fg(v, s, z, cond.k)
    rows = end[1 : 1 + ng]
    viol = ca.mmax(ca.vertcat(cond.lbg - rows, rows - cond.ubg, 0))
    return ca.Function(f"casadi_sqp_{formulation}_solve", [u0, s, z],
                       [v, end[1 + ng :], ca.vertcat(end[0], viol, converged)],
                       ["u0", "s", "z"], ["v", "x", "fvc"])


class GeneratedSqp(Kernel):
    """The compiled :func:`solver_function` behind the kernel's interface (``solve`` ->
    :class:`~replay.stack.mpc.kernel.KernelResult`), for one :class:`Condensed`, one
    iteration limit and one tolerance (the code holds them, and the scenario's numbers).
    The generated code counts no iterations: ``iterations`` and ``qp_iterations`` are -1.
    """

    def __init__(self, lib: ctypes.CDLL, fn: ca.Function, cond: Condensed, max_iter: int,
                 tol: float) -> None:  # not the kernel's constructor: another symbol
        self.cond, self.max_iter, self.tol = cond, max_iter, tol
        self._call = getattr(lib, fn.name())
        self._call.restype = ctypes.c_int
        self._call.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        checkout = getattr(lib, f"{fn.name()}_checkout")
        checkout.restype = ctypes.c_int
        self._mem = int(checkout())
        if self._mem < 0:
            raise RuntimeError(f"{fn.name()}: no memory for a solve")
        nx = cond.ocp.nx
        self._u0, self._s, self._z = np.zeros(cond.nu), np.zeros(nx), np.zeros(nx // 2)
        self._v, self._x, self._fvc = np.zeros(cond.nv), np.zeros(cond.nx_all), np.zeros(3)
        self._arg = (ctypes.c_void_p * max(fn.sz_arg(), 3))(
            *[a.ctypes.data for a in (self._u0, self._s, self._z)])
        self._res = (ctypes.c_void_p * max(fn.sz_res(), 3))(
            *[a.ctypes.data for a in (self._v, self._x, self._fvc)])
        self._iw = np.zeros(fn.sz_iw() + 1, dtype=np.int64)
        self._w = np.zeros(fn.sz_w() + 1)
        self._lib = lib  # keeps the library loaded

    def solve(self, u0: F64, s: F64, z: F64, max_iter: int, tol: float,
              rti: bool = False) -> KernelResult:
        """The generated SQP from the inputs ``u0 (N, 6)``; ``max_iter`` and ``tol`` must
        be those it was built for; there is no real-time iteration."""
        if rti or max_iter != self.max_iter or tol != self.tol:
            raise ValueError(f"the generated SQP runs {self.max_iter} iterations at tol "
                             f"{self.tol:g}, no rti; asked {max_iter}, {tol:g}, rti {rti}")
        self._u0[:] = u0.reshape(-1)
        self._s[:], self._z[:] = s, z
        code = self._call(self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data,
                          self._mem)
        converged = code == 0 and self._fvc[2] == 1.0
        return KernelResult(self._v.copy(), self._x.reshape(-1, self._s.size).copy(),
                            float(self._fvc[0]), float(self._fvc[1]), 0 if converged else 1,
                            -1, -1)


def load_generated(cond: Condensed, formulation: str, max_iter: int = KERNEL_MAX_ITER,
                   tol: float = TOL) -> tuple[GeneratedSqp | None, str]:
    """The compiled generated SQP (built on first use: about 25 s for the condensed NLP,
    see docs/mpc-solver.md), or None and the reason (no compiler,
    ``STIBVS_MPC_COMPILE=0``, a failed build). The cache key holds the code's inputs:
    the scenario's numbers, the CasADi version and the text of the modules it is made of."""
    fn = solver_function(cond, formulation, max_iter, tol)

    def sources() -> list[tuple[str, str, str]]:
        gen = ca.CodeGenerator(fn.name(), {"with_header": False,
                                           "casadi_int": "long long int"})
        gen.add(fn)
        return [(fn.name(), gen.dump(), OPT)]

    from replay.stack import model
    from replay.stack.mpc import condensed, fast, ocp

    texts = [Path(m.__file__ or "").read_text() for m in (model, condensed, fast, ocp)]
    numbers = repr([a.tolist() for a in (cond.k, *cond.ocp.bounds_np)])
    key = digest(formulation, repr(cond.shape), numbers, str(ca.CasadiMeta.version()), OPT,
                 repr((max_iter, tol)), Path(__file__).read_text(), *texts)
    lib, note = load_library(fn.name().replace("_", "-"), key, sources,
                             "STIBVS_MPC_COMPILE")
    if lib is None:
        return None, note
    return GeneratedSqp(lib, fn, cond, max_iter, tol), note


class CodegenMpc(FastMpc):
    """The fast back-end with CasADi's generated SQP (``formulation``) in the compiled
    kernel's place."""

    backend = "casadi_codegen"

    def __init__(self, scenario: Scenario, z_star: F64, formulation: str = "condensed") -> None:
        super().__init__(scenario, z_star)
        self.kernel, self.kernel_note = load_generated(Condensed(self.ocp), formulation)
