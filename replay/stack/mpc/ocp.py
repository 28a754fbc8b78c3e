"""The OCP (9a)-(9d), built once, in one place, for every ``nlpsol`` back-end.

Multiple shooting over ``N = mpc.horizon`` steps. Decision variables, in this order:

- ``U_j`` (6), ``j = 0..N-1``: the inputs V(k+j|k) [m/s, rad/s];
- ``Y_j`` (2n), ``j = 1..N``: the predicted features in scaled form,
  ``X_j = s* + STATE_SCALE_PX * Y_j`` [px];
- ``t`` (1, soft terminal only): the slack of (9d) in units of ``cost_scale``.

``X_0 = s`` (the measurement) is a parameter, not a variable: it is neither bounded by
(7) (a measured point out of the image would make every OCP infeasible) nor free.
Parameters ``p = [s (2n) [px]; z (n) [m]]``, with ``mpc.actuation = "plant"`` ``vec(M)``
(36) after ``z``, and with the joint-rate rows ``vec(R)`` (6m) after that: the
model parameters ``zm`` follow ``s`` (:meth:`Ocp.model_params`).
The depth ``z`` is ``z*`` of the scene in the *unknown*-depth case (the default) and the
measured (or estimated) depth of the solve otherwise; either way it is held constant over
the horizon (the paper's (4)/(5) has no depth dynamics). ``M`` (6x6, column-major) maps the
commanded twist to the one the plant realises, linearised at the trigger and held over the
horizon; the commanded case is ``M = I`` and has no such parameter (its NLP is the paper's).

- Cost (9a): ``sum_{j<N} e_j'Qe_j + U_j'RU_j + e_N'Pe_N``, ``e_j = X_j - s*``,
  ``Q = q I``, ``R = diag(r_trans x3, r_rot x3)``, ``P = p I`` [cost units].
- Dynamics (5): ``X_{j+1} = X_j + dt L(z, X_j) U_j`` (``M U_j`` with the plant's map)
  via :func:`replay.stack.model.nominal_step_sym`.
- (6): ``|U_j| <= v_max`` as variable bounds; (7): ``u_bounds``/``v_bounds`` on ``X_1..X_N``;
  with the realisable set's ``mpc.joint_rate_limits`` also the joint rates
  ``|R U_j| <= (1 - rate_margin) joint_rate_limits`` as rows of ``g`` before (9d)'s (``R``
  (m x 6): the plant's joint rates per unit twist at the trigger, held over the horizon;
  none known: zero rows, the box alone).
- (9d): ``e_N'Pe_N <= alpha_Ef``. ``mpc.terminal`` picks the remedy for PAPER-NOTES item 4:
  ``"soft"`` (default) adds the slack, ``e_N'Pe_N <= alpha_Ef + t``, ``t >= 0``, and the
  exact L1 penalty ``terminal_penalty * t`` to the cost; ``"hard"`` keeps (9d) as printed
  (infeasible from the paper's s(0)); ``"none"`` drops it.

Scaling (numerical only, the optimum is unchanged): states are scaled by
``STATE_SCALE_PX`` and the objective, the slack and the terminal row by ``COST_SCALE``.
Unscaled (cost ~1e9, states ~300 px, inputs ~0.5) the SQP/qrqp back-end diverges. The
sqpmethod path of the fast back-end (measured before the condensed kernel of
:mod:`replay.stack.mpc.condensed` took the common case) is sensitive to ``COST_SCALE``
on the cold, saturated first solve from the paper's s(0) with the soft (9d) (measured:
1e6 solves all 100 closed-loop steps; 1e5, 2e6, 5e6 and 3e7 fail the first solve, and
then every later one, since the zero fallback does not move the camera; seeding the (9d)
multiplier with the penalty did not help).
IPOPT is insensitive. ``terminal = "none"`` converges in 4 SQP iterations at any scale,
so the slack of the exact penalty (zero curvature, a strong linear pull) is the culprit.
"""

from __future__ import annotations

import math
from abc import abstractmethod
from dataclasses import dataclass
from time import perf_counter, process_time
from typing import Generic, NamedTuple, TypedDict, TypeVar

import casadi as ca
import numpy as np

from replay.config.scenario import Scenario
from replay.stack.model import nominal_step_sym, predict
from replay.stack.mpc.base import Mpc
from replay.types import F64, JsonValue, Plan

STATE_SCALE_PX = 100.0  # [px] per unit of the scaled state Y
COST_SCALE = 1e6  # [cost units] per unit of the scaled objective (see the module doc)
MET_RTOL = 1e-9  # terminal_met: value <= alpha_Ef (1 + MET_RTOL)
ACTIVE_RTOL = 1e-6  # terminal_active: value >= alpha_Ef (1 - ACTIVE_RTOL)

#: a solver's options (``casadi.nlpsol``, ``qpsol``): plain data
Options = dict[str, JsonValue]


class SolverStats(TypedDict, total=False):
    """What the solve reads of ``solver.stats()`` (the solver reports more)."""

    return_status: str
    success: bool
    iter_count: int


@dataclass(frozen=True)
class Ocp:
    """The NLP of (9a)-(9d) and everything needed to pack, unpack and judge its points."""

    horizon: int
    dt: float  # [s]
    lam: float  # focal length [px]
    depth: str  # "unknown" (z = z*), "known" or "estimated" (z passed to solve)
    actuation: str  # "commanded" (V realised) or "plant" (M V, M passed to solve)
    rate_limit: F64  # (m,) (1 - rate_margin) joint_rate_limits; empty without the rows
    terminal: str  # "soft", "hard" or "none"
    s_star: F64  # (2n,) desired features [px]
    z_star: F64  # (n,) desired depths [m]
    alpha_ef: float  # (9d) level [cost units]
    penalty: float  # exact-penalty weight of the soft (9d)
    q: float
    r_diag: F64  # (6,) diagonal of R
    p: float
    v_max: F64  # (6,) bounds of (6)
    x_lo: F64  # (2n,) lower bounds of (7) [px]
    x_hi: F64  # (2n,) upper bounds of (7) [px]
    cost_scale: float
    nlp: dict[str, ca.SX]  # {"x", "p", "f", "g"}
    bounds: tuple[ca.DM, ca.DM, ca.DM, ca.DM]  # lbx, ubx, lbg, ubg (built once)

    @property
    def bounds_np(self) -> tuple[F64, F64, F64, F64]:
        """The same bounds as numpy arrays (cached)."""
        cached = self.__dict__.get("_bounds_np")
        if cached is None:
            cached = tuple(np.asarray(b, dtype=float).reshape(-1) for b in self.bounds)
            object.__setattr__(self, "_bounds_np", cached)
        return cached  # type: ignore[no-any-return]
    roll: ca.Function  # (s, U (6xN), zm) -> X (2n x N+1), the model (5) rolled out
    guess: ca.Function  # (s, U (6xN), zm) -> w: :meth:`initial_w` in one call

    @property
    def nx(self) -> int:
        return int(self.s_star.size)

    @property
    def zero_inputs(self) -> F64:
        """``(N, 6)`` zeros: the initial inputs without a warm plan."""
        return np.zeros((self.horizon, 6))

    @property
    def n_w(self) -> int:
        return self.horizon * (6 + self.nx) + (1 if self.terminal == "soft" else 0)

    def depths(self, z: F64 | None) -> F64:
        """The depths [m] the model uses: z* (unknown depth), the measured ``z`` (known),
        the estimated ``z`` (estimated; z* when no estimate is passed)."""
        if self.depth == "unknown" or (self.depth == "estimated" and z is None):
            return self.z_star
        if z is None:
            raise ValueError("known-depth OCP: solve() needs the measured depths z")
        zv = np.asarray(z, dtype=float).reshape(-1)
        if zv.size != self.z_star.size or not np.all(np.isfinite(zv)) or np.any(zv <= 0):
            raise ValueError(f"z must hold {self.z_star.size} finite positive depths [m]")
        return zv

    @property
    def rate_rows(self) -> int:
        """The joints whose rates are rows of the OCP (``mpc.joint_rate_limits``)."""
        return int(self.rate_limit.size)

    @property
    def nz(self) -> int:
        """The size of the model parameters ``zm``: the depths, ``vec(M)`` with the plant's
        actuation map, ``vec(R)`` with the joint-rate rows."""
        return self.z_star.size + (36 if self.actuation == "plant" else 0) + 6 * self.rate_rows

    def model_params(self, z: F64 | None, actuation: F64 | None = None,
                     rates: F64 | None = None) -> F64:
        """``zm``, the model's parameters of one solve: :meth:`depths` of ``z``, then, with
        ``actuation = "plant"``, ``vec(M)`` (column-major) of the 6x6 map ``actuation``
        from the commanded to the realised twist (the identity when None: a plant without
        one), then, with the joint-rate rows, ``vec(R)`` of ``rates`` (m x 6, the joint
        rates per unit twist; zeros when None: no rows bind). ValueError for a map of
        another shape or not finite."""
        parts = [self.depths(z)]
        if self.actuation == "plant":
            parts.append(_checked(actuation, np.eye(6), (6, 6), "actuation map"))
        if self.rate_rows:
            parts.append(_checked(rates, np.zeros((self.rate_rows, 6)), (self.rate_rows, 6),
                                  "joint-rate map"))
        return np.concatenate([p.reshape(-1, order="F") for p in parts])

    def realised_inputs(self, inputs: F64, zm: F64) -> F64:
        """The twists (N, 6) the model moves the camera with for ``inputs``: ``M V``."""
        if self.actuation != "plant":
            return inputs
        m = zm[self.z_star.size :].reshape(6, 6, order="F")
        return np.asarray(inputs @ m.T)

    def params(self, s: F64, zm: F64) -> F64:
        return np.concatenate([s, zm])

    def terminal_value(self, states: F64) -> float:
        """``E = e_N' P e_N`` of (9d) [cost units]."""
        e = states[-1] - self.s_star
        return float(self.p * (e @ e))

    def nominal_cost(self, inputs: F64, states: F64, terminal: float | None = None) -> float:
        """(9a) on a plan, without any penalty [cost units]; ``terminal``: its
        :meth:`terminal_value`, when the caller has it."""
        e = states[:-1] - self.s_star  # ndarray.sum: np.sum's reduction, without its wrapper
        stage = self.q * float((e * e).sum()) + float((inputs * inputs * self.r_diag).sum())
        return stage + (self.terminal_value(states) if terminal is None else terminal)

    def objective(self, inputs: F64, states: F64) -> float:
        """The objective as solved: (9a) plus, for the soft (9d), the penalty at the
        smallest feasible slack ``t = max(0, E - alpha_Ef)``."""
        j = self.nominal_cost(inputs, states)
        if self.terminal == "soft":
            j += self.penalty * max(0.0, self.terminal_value(states) - self.alpha_ef)
        return j

    def pack(self, inputs: F64, states: F64) -> F64:
        """Decision vector from ``inputs (N, 6)`` and ``states (N+1, 2n)`` (row 0 ignored)."""
        y = (states[1:] - self.s_star) / STATE_SCALE_PX
        parts = [inputs.reshape(-1), y.reshape(-1)]
        if self.terminal == "soft":
            t = max(0.0, self.terminal_value(states) - self.alpha_ef) / self.cost_scale
            parts.append(np.array([t]))
        return np.concatenate(parts)

    def unpack(self, w: F64, s: F64) -> tuple[F64, F64]:
        """``(inputs (N, 6), states (N+1, 2n))`` from a decision vector; ``states[0] = s``."""
        n, nx = self.horizon, self.nx
        inputs = w[: 6 * n].reshape(n, 6).copy()
        states = np.empty((n + 1, nx))
        states[0] = s
        states[1:] = self.s_star + STATE_SCALE_PX * w[6 * n : 6 * n + nx * n].reshape(n, nx)
        return inputs, states

    def shifted_inputs(self, warm: Plan, shift: int) -> F64:
        """The warm plan's inputs shifted by ``shift`` (the last repeated), clipped to (6)."""
        u = np.asarray(warm.inputs, dtype=float)
        if u.shape != (self.horizon, 6):
            raise ValueError(f"warm plan inputs must be ({self.horizon}, 6), got {u.shape}")
        if shift < 0:
            raise ValueError(f"shift must be >= 0, got {shift}")
        k = min(shift, self.horizon - 1)
        out = np.empty_like(u)
        out[: self.horizon - k] = u[k:]
        out[self.horizon - k :] = u[-1]
        np.clip(out, -self.v_max, self.v_max, out=out)
        return out

    def initial_guess(self, s: F64, zm: F64, warm: Plan | None, shift: int) -> tuple[F64, F64]:
        """Warm start: shifted inputs, states re-rolled from ``s`` by (5) and clipped to
        (7); with no warm plan, ``U = 0`` and ``X = s`` repeated (clipped)."""
        if warm is None:
            inputs = np.zeros((self.horizon, 6))
            states = np.tile(s, (self.horizon + 1, 1))
        else:
            inputs = self.shifted_inputs(warm, shift)
            states = np.asarray(self.roll(s, inputs.T, zm)).T
        states[1:] = np.clip(states[1:], self.x_lo, self.x_hi)
        return inputs, states

    def initial_w(self, s: F64, zm: F64, warm: Plan | None, shift: int) -> F64:
        """:meth:`initial_guess` packed as a decision vector; with a warm plan, the roll,
        the clipping to (7) and the packing are one CasADi call (:attr:`guess`)."""
        if warm is None:
            return self.pack(*self.initial_guess(s, zm, warm, shift))
        u = self.shifted_inputs(warm, shift)
        return np.asarray(self.guess(s, u.T, zm)).reshape(-1)

    def fallback(self, s: F64, zm: F64, warm: Plan | None, shift: int) -> tuple[F64, F64, str]:
        """The plan of a failed solve: the shifted warm plan (states re-predicted with
        :func:`replay.stack.model.predict`, so (7) may not hold), else zero velocity."""
        if warm is None:
            return np.zeros((self.horizon, 6)), np.tile(s, (self.horizon + 1, 1)), "zero"
        inputs = self.shifted_inputs(warm, shift)
        z = zm[: self.z_star.size]
        moved = self.realised_inputs(inputs, zm)
        return inputs, predict(s, moved, z, self.lam, self.dt), "shifted"


def _checked(a: F64 | None, default: F64, shape: tuple[int, int], what: str) -> F64:
    """``a`` (``default`` when None) as a float array of ``shape``; ValueError otherwise."""
    m = default if a is None else np.asarray(a, dtype=float)
    if m.shape != shape or not np.isfinite(m).all():
        raise ValueError(f"the {what} must be {shape[0]}x{shape[1]} and finite, "
                         f"got shape {m.shape}")
    return m


def check_features(s: F64, nx: int) -> F64:
    """The measured features as a flat float array; ValueError unless ``nx`` finite values."""
    sv = np.asarray(s, dtype=float).reshape(-1)
    if sv.size != nx or not np.isfinite(sv).all():
        raise ValueError(f"s must hold {nx} finite features [px], got {np.asarray(s)!r}")
    return sv


def build_ocp(scenario: Scenario, z_star: F64) -> Ocp:
    """Build the SX NLP of (9a)-(9d) for a scenario and the scene's ``z*`` [m]."""
    m = scenario.mpc
    s_star = np.asarray(scenario.target.desired_features, dtype=float)
    zs = np.asarray(z_star, dtype=float).reshape(-1)
    nx = s_star.size
    if zs.size != nx // 2 or not np.all(np.isfinite(zs)) or np.any(zs <= 0):
        raise ValueError(f"z_star must hold {nx // 2} finite positive depths [m]")
    x_lo = np.array([m.u_bounds[0], m.v_bounds[0]] * (nx // 2))
    x_hi = np.array([m.u_bounds[1], m.v_bounds[1]] * (nx // 2))
    r_diag = np.array([m.r_trans] * 3 + [m.r_rot] * 3)
    cost_scale = COST_SCALE
    nlp = _nlp(scenario, s_star, r_diag, cost_scale)
    bounds = _bounds(scenario, x_lo, x_hi, s_star, cost_scale)
    return Ocp(
        horizon=m.horizon, dt=m.dt, lam=scenario.camera.focal_px, depth=m.depth,
        actuation=m.actuation, rate_limit=rate_limit(scenario),
        terminal=m.terminal, s_star=s_star, z_star=zs, alpha_ef=scenario.trigger.alpha_ef,
        penalty=m.terminal_penalty, q=m.q, r_diag=r_diag, p=m.p,
        v_max=np.asarray(m.input_bounds, dtype=float), x_lo=x_lo, x_hi=x_hi,
        cost_scale=cost_scale,
        nlp=nlp, bounds=bounds, roll=_roll(scenario, nx),
        guess=_guess(scenario, nx, s_star, x_lo, x_hi, cost_scale),
    )


def rate_limit(sc: Scenario) -> F64:
    """The joint-rate rows' bounds ``(1 - rate_margin) joint_rate_limits`` [m/s or rad/s]
    in the realisable set through the Jacobian (``MpcConfig.joint_rate_rows``), else empty."""
    m = sc.mpc
    if not m.joint_rate_rows:
        return np.zeros(0)
    limits: F64 = np.asarray(m.joint_rate_limits, dtype=float)
    return limits * (1.0 - m.rate_margin)


#: a CasADi symbol: ``SX`` (the NLP and the kernel's functions) or ``MX`` (Opti)
Sym = TypeVar("Sym", ca.SX, ca.MX)


class ModelSym(NamedTuple, Generic[Sym]):
    """The model parameters ``zm`` as a symbol (:meth:`Ocp.model_params`) and its parts:
    the depths ``z`` (n), the 6x6 map ``m`` (None without it), the m x 6 joint-rate map
    ``r`` (None without the rows)."""

    zm: Sym
    z: Sym
    m: Sym | None
    r: Sym | None


def split_model_params(zm: Sym, nx: int, actuation: str, rate_rows: int) -> ModelSym[Sym]:
    """The parts of the model parameters ``zm`` (:class:`ModelSym`; an ``SX`` symbol, or
    an Opti ``MX`` parameter)."""
    n_pts = nx // 2
    mm = ca.reshape(zm[n_pts : n_pts + 36], 6, 6) if actuation == "plant" else None
    at = n_pts + (36 if mm is not None else 0)
    rr = ca.reshape(zm[at : at + 6 * rate_rows], rate_rows, 6) if rate_rows else None
    return ModelSym(zm, zm[:n_pts] if (mm is not None or rr is not None) else zm, mm, rr)


def model_param_sym(nx: int, actuation: str, rate_rows: int = 0) -> ModelSym[ca.SX]:
    """The model parameters of an OCP as a new symbol (:func:`split_model_params`)."""
    size = nx // 2 + (36 if actuation == "plant" else 0) + 6 * rate_rows
    plain = actuation != "plant" and not rate_rows
    return split_model_params(ca.SX.sym("z" if plain else "zm", size), nx, actuation,
                              rate_rows)


def moved_by(m: Sym | None, u: Sym) -> Sym:
    """The twist the model (5) moves the camera with: ``M u``, or ``u`` without a map."""
    return u if m is None else ca.mtimes(m, u)


def _nlp(sc: Scenario, s_star: F64, r_diag: F64, cost_scale: float) -> dict[str, ca.SX]:
    """Variables, objective (9a) (+ penalty) and constraints (5), (9d), scaled."""
    m, lam = sc.mpc, sc.camera.focal_px
    n, nx = m.horizon, s_star.size
    s = ca.SX.sym("s", nx)
    zm, z, mm, rr = model_param_sym(nx, m.actuation, rate_limit(sc).size)
    us = [ca.SX.sym(f"U{j}", 6) for j in range(n)]
    ys = [ca.SX.sym(f"Y{j + 1}", nx) for j in range(n)]
    xs = [s, *(ca.DM(s_star) + STATE_SCALE_PX * y for y in ys)]
    r = ca.DM(r_diag)
    f = ca.SX(0)
    gaps = []
    for j in range(n):
        e = xs[j] - s_star
        f += m.q * ca.dot(e, e) + ca.dot(r * us[j], us[j])
        step = nominal_step_sym(xs[j], moved_by(mm, us[j]), z, lam, m.dt)
        gaps.append((xs[j + 1] - step) / STATE_SCALE_PX)
    if rr is not None:  # the joint rates, before (9d)'s row (the compiled SQP's last)
        gaps += [ca.mtimes(rr, u) for u in us]
    e_n = xs[n] - s_star
    big_e = m.p * ca.dot(e_n, e_n)
    f += big_e
    w = [*us, *ys]
    if m.terminal == "soft":
        t = ca.SX.sym("t")
        w.append(t)
        f += m.terminal_penalty * cost_scale * t
        gaps.append(big_e / cost_scale - t)
    elif m.terminal == "hard":
        gaps.append(big_e / cost_scale)
    return {"x": ca.vertcat(*w), "p": ca.vertcat(s, zm), "f": f / cost_scale,
            "g": ca.vertcat(*gaps)}


def _bounds(
    sc: Scenario, x_lo: F64, x_hi: F64, s_star: F64, cost_scale: float
) -> tuple[ca.DM, ca.DM, ca.DM, ca.DM]:
    """``lbx, ubx, lbg, ubg`` (DM): (6) on U, (7) on Y, ``t >= 0``, gaps = 0, (9d) row,
    the joint-rate rows."""
    m = sc.mpc
    n = m.horizon
    vm = np.asarray(m.input_bounds, dtype=float)
    lbx = [np.tile(-vm, n), np.tile((x_lo - s_star) / STATE_SCALE_PX, n)]
    ubx = [np.tile(vm, n), np.tile((x_hi - s_star) / STATE_SCALE_PX, n)]
    rates = rate_limit(sc)
    lbg, ubg = [np.zeros(n * s_star.size), np.tile(-rates, n)], [np.zeros(n * s_star.size),
                                                                 np.tile(rates, n)]
    if m.terminal == "soft":
        lbx.append(np.zeros(1))
        ubx.append(np.full(1, np.inf))
    if m.terminal != "none":
        lbg.append(np.full(1, -np.inf))
        ubg.append(np.full(1, sc.trigger.alpha_ef / cost_scale))
    return tuple(ca.DM(np.concatenate(b)) for b in (lbx, ubx, lbg, ubg))  # type: ignore[return-value]


def _roll(sc: Scenario, nx: int) -> ca.Function:
    """``(s, U (6xN), zm) -> X (2n x N+1)``: the nominal model (5) rolled over the inputs
    (the same :func:`nominal_step_sym` as the NLP; equals :func:`replay.stack.model.predict`
    of :meth:`Ocp.realised_inputs`)."""
    n = sc.mpc.horizon
    s = ca.SX.sym("s", nx)
    zm, z, mm, _ = model_param_sym(nx, sc.mpc.actuation, rate_limit(sc).size)
    u = ca.SX.sym("U", 6, n)
    xs = [s]
    for j in range(n):
        xs.append(nominal_step_sym(xs[-1], moved_by(mm, u[:, j]), z, sc.camera.focal_px,
                                   sc.mpc.dt))
    return ca.Function("roll", [s, u, zm], [ca.horzcat(*xs)])


def _guess(sc: Scenario, nx: int, s_star: F64, x_lo: F64, x_hi: F64,
           cost_scale: float) -> ca.Function:
    """``(s, U (6xN), zm) -> w``: the states rolled from ``s`` by (5), clipped to (7), packed
    with ``U`` as :meth:`Ocp.pack` does (the smallest feasible slack of the soft (9d))."""
    n, m = sc.mpc.horizon, sc.mpc
    s = ca.SX.sym("s", nx)
    zm, z, mm, _ = model_param_sym(nx, m.actuation, rate_limit(sc).size)
    u = ca.SX.sym("U", 6, n)
    x = s
    ys = []
    for j in range(n):
        x = nominal_step_sym(x, moved_by(mm, u[:, j]), z, sc.camera.focal_px, m.dt)
        xc = ca.fmin(ca.fmax(x, ca.DM(x_lo)), ca.DM(x_hi))
        ys.append((xc - ca.DM(s_star)) / STATE_SCALE_PX)
    parts = [ca.vec(u), *ys]
    if m.terminal == "soft":
        e_n = STATE_SCALE_PX * ys[-1]
        parts.append(ca.fmax(0, m.p * ca.dot(e_n, e_n) - sc.trigger.alpha_ef) / cost_scale)
    return ca.Function("guess", [s, u, zm], [ca.vertcat(*parts)])


class NlpsolMpc(Mpc):
    """The solve of every ``nlpsol`` back-end: warm start, call, failure as data, Plan.

    Subclasses only say which solver (:meth:`_make_solver`). Stateless between calls
    (no duals are carried over), so the same inputs give bit-identical Plans.
    """

    def __init__(self, scenario: Scenario, z_star: F64) -> None:
        self.ocp = build_ocp(scenario, z_star)
        self.max_iter = scenario.mpc.max_iter
        self.solver = self._make_solver(self.ocp)

    @abstractmethod
    def _make_solver(self, ocp: Ocp) -> ca.Function:
        """The ``casadi.nlpsol`` Function for ``ocp.nlp``."""

    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1,
        actuation: F64 | None = None, rates: F64 | None = None,
    ) -> Plan:
        """Solve (9a)-(9d) from the measured ``s`` [px] (and ``z`` [m], known depth)."""
        t0, c0 = perf_counter(), process_time()
        ocp = self.ocp
        sv = check_features(s, ocp.nx)
        zv = ocp.model_params(z, actuation, rates)
        return self._solve_nlp(sv, zv, warm, shift, ocp.initial_w(sv, zv, warm, shift), t0, c0)

    def _solve_nlp(self, sv: F64, zv: F64, warm: Plan | None, shift: int, w0: F64,
                   t0: float, c0: float, before: str = "", iters0: int = 0,
                   retry: F64 | None = None, retry_name: str = "") -> Plan:
        """The NLP from ``w0`` (if that fails, from ``retry``, if given; then the rescue
        solver from ``w0``, then the fallback plan); ``before`` and ``iters0``: what ran
        earlier in the same call (added to the status and the count)."""
        ocp = self.ocp
        ok, w, cost, status, iters = self._call(self.solver, ocp, sv, zv, w0)
        if not ok and retry is not None:
            ok, w, cost, status2, it2 = self._call(self.solver, ocp, sv, zv, retry)
            status = f"{status2} (from {retry_name} after {status})" if ok else status
            iters += it2
        rescue = None if ok else self._rescue_solver()  # built at the first failure
        if rescue is not None:
            ok, w, cost, status2, it2 = self._call(rescue, ocp, sv, zv, w0)
            status = f"{status2} (rescued by ipopt after {status})" if ok else status
            iters += it2
        fallback = ""
        if ok:
            inputs, states = ocp.unpack(w, sv)
        else:
            inputs, states, fallback = ocp.fallback(sv, zv, warm, shift)
            cost = ocp.objective(inputs, states)
        status = f"{status} (after {before})" if before else status
        return make_plan(ocp, inputs, states, cost, ok, status, iters0 + iters, t0, c0,
                         fallback, self.backend)

    def _rescue_solver(self) -> ca.Function | None:
        """A second solver tried on the same NLP when the first fails (none by default)."""
        return None

    @staticmethod
    def _call(solver: ca.Function, ocp: Ocp, sv: F64, zv: F64,
              w0: F64) -> tuple[bool, F64, float, str, int]:
        """One solve; ``ok`` only for a finite, verified answer (see :func:`verified`)."""
        lbx, ubx, lbg, ubg = ocp.bounds
        res = solver(x0=w0, p=ocp.params(sv, zv),
                     lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = _stats(solver)
        w = np.asarray(res["x"]).reshape(-1)
        cost = float(res["f"]) * ocp.cost_scale
        status = str(stats.get("return_status", "unknown"))
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        ok = ok and math.isfinite(cost) and verified(ocp, w, np.asarray(res["g"]).reshape(-1))
        if bool(stats.get("success", False)) and not ok:
            status = f"{status}, rejected: not a feasible plan"
        return ok, w, cost, status, int(stats.get("iter_count", -1))


#: tolerance of the plan check, on the scaled NLP's variables and constraints
VERIFY_TOL = 1e-6


def verified(ocp: Ocp, w: F64, g: F64) -> bool:
    """A solver's answer is used only if the decision vector respects its bounds ((6) on
    the inputs, (7) on the states, the slack) and every constraint ((5) as the shooting
    gaps, (9d)) holds within ``VERIFY_TOL``, checked on the returned values: a QP failure
    can be reported as a success, and such a plan must never reach the robot."""
    lbx, ubx, lbg, ubg = ocp.bounds_np
    tol = VERIFY_TOL
    return bool(np.all(w >= lbx - tol) and np.all(w <= ubx + tol)
                and np.all(g >= lbg - tol) and np.all(g <= ubg + tol))


def _stats(solver: ca.Function) -> SolverStats:
    """``solver.stats()``, or a failure record (sqpmethod's convexified variants raise in
    ``stats()`` after some failed solves in CasADi 3.8.2)."""
    try:
        got = solver.stats()
    except RuntimeError as err:
        return {"return_status": f"stats_failed: {err}".splitlines()[0], "success": False}
    out: SolverStats = {}
    if "return_status" in got:
        out["return_status"] = str(got["return_status"])
    if "success" in got:
        out["success"] = bool(got["success"])
    if "iter_count" in got:
        out["iter_count"] = int(got["iter_count"])
    return out


def make_plan(
    ocp: Ocp, inputs: F64, states: F64, cost: float, success: bool, status: str,
    iterations: int, t0: float, c0: float, fallback: str, backend: str,
) -> Plan:
    """Assemble the Plan, with the (9d) record and the timings since ``t0``/``c0``."""
    value = ocp.terminal_value(states)
    return Plan(
        inputs=inputs, states=states, cost=cost,
        cost_nominal=ocp.nominal_cost(inputs, states, value), success=success, status=status,
        iterations=iterations, solve_ms=(perf_counter() - t0) * 1e3,
        cpu_ms=(process_time() - c0) * 1e3,
        terminal_active=value >= ocp.alpha_ef * (1 - ACTIVE_RTOL),
        terminal_met=value <= ocp.alpha_ef * (1 + MET_RTOL), terminal_value=value,
        fallback=fallback, backend=backend,
    )
