"""The certificates of the ``certified`` policy: tight, trajectory-wise bounds in place of
the global constants of (10)-(12), (19).

**Lipschitz constants along the plan.** For ``f(s, V) = s + dt L(s, z) V`` (5) the
Jacobian is ``df/ds = I + dt d(L V)/ds``, block diagonal with one 2x2 block per point::

    G = [[Tz/z + v wx/lam - 2 u wy/lam,   u wx/lam + wz              ],
         [-v wy/lam - wz,                 Tz/z + 2 v wx/lam - u wy/lam]]

For fixed ``V`` and ``z`` (unknown depth: z = z*; known depth: the depths held over the
horizon) ``G`` is affine in ``(u, v)``: ``G(c + delta) = G(c) + G_lin(delta)`` with
``vec(G_lin(delta)) = M delta``, ``M = (1/lam) [[-2wy, wx], [wx, 0], [0, -wy], [-wy, 2wx]]``.
Over the ball ``||s - s_hat|| <= beta`` each point moves within a disc of radius beta, so

    ||df/ds||_2 <= max_i ||I + dt G_i(s_hat)||_2 + dt beta ||M||_2

(triangle inequality, and ``||A||_2 <= ||A||_F = ||vec A||``): a rigorous closed-form
bound, exactly 1 at V = 0 (:func:`lipschitz_cf_along_plan`).

**Lemma 2, tight** (:func:`lemma2_step`): with ``||s_true - s_hat|| <= beta_j`` at step j,
the mean-value inequality on the segment (inside the ball) gives
``beta_{j+1} = C_f(j) beta_j + xi_bar(V_j)``, ``beta_0 = eps_trk``; with a global C_f and
xi_bar and beta_0 = 0 it is (12). ``xi_bar`` is the model's bound over the step's ball
(:func:`replay.stack.residual.xi_bound`: from its parts, a function of the state too), and
``eps_trk`` the tracker's bound at the measured features (by view where the model has a
table, :func:`replay.stack.residual.tracker_bound`).

**Decrease, tight** (:func:`decrease_margins`): (19) with its disturbance terms from the
tube. J* is what the controller computes, from measured states (and what the audit of
(20) checks): the MPC at ``k_i + d`` starts from a measurement within ``eps_trk`` of the
true state, which is within ``beta_d`` of the prediction, so that start is within
``gamma_0 = beta_d + eps_trk`` of it; the tail of the old plan from there stays within
``gamma_{l+1} = C_f(d+l; gamma_l) gamma_l`` of the old prediction (no disturbance: both
are nominal predictions). So
``C_E C_f^{N-d} xi_bar`` becomes ``C_E gamma_{N-d}`` and
``L_S = C_F sum_{i=0}^{N-d-1} C_f^i xi_bar`` becomes ``C_F sum_{l=0}^{N-d-1} gamma_l``;
``L_Q``, ``L_P``, ``sigma``, ``B`` are those of (19) (``replay.stack.trigger.trigger_terms``).
With the quadratic costs (``trigger.norm = "squared"``) the global Lipschitz constants
C_F (14) and C_E (Assumption 3) become the costs' own bounds over each ball
(:func:`cost_lipschitz`): the candidate applies the old plan's inputs, so only the state
part of F changes, and for ``w ||e||^2`` with ``||delta|| <= gamma``,
``|w ||e + delta||^2 - w ||e||^2| = w |2 e'delta + delta'delta| <= w (2 ||e|| + gamma) gamma``
(exact algebra, no assumption on where the ball lies), with ``w = q`` at the tail's steps
and ``w = p`` at its end, ``e`` the old prediction's error there. (The ``literal`` norms
keep C_F and C_E: their (19) does not compare costs.)

**The rule** (:func:`certify`):

- *guard*: when the model carries its calibration envelope and the trigger's measured
  error, the plan's largest ``||V_j||``, the features' distance to (7), their apparent size
  or the model depths leave it (:func:`outside_envelope`), d = 1, uncertified, bound
  ``outside``: the model says nothing there.
- *approach* (``||e_hat(k_i)|| > eps_goal``): the largest ``d <= N-1`` such that for
  every ``j <= d`` the tube (every predicted feature padded by ``beta_j``) is inside the
  bounds (7) and, by ``trigger.approach``, either the tight decrease holds at d
  (``decrease``) or the error envelope holds (``envelope``, :func:`envelope_margins`: the
  true error stays within ``max(||e_m|| + beta_0, eps_hold)`` and its certified bound at
  ``k_i + d`` is ``sigma`` times the planned progress below the one at ``k_i``); none:
  d = 1, uncertified. The tight decrease is the stricter of the two; the audit reports it
  for every envelope certificate too.
- *actuation* (``trigger.actuation = "plant"``): the approach tube is centred on the
  rollout of (5) from the measured features under the twists the plant's kinematic model
  realises for the plan's inputs, the depths moving with them (:func:`realised_rollout`;
  joint limits and singularities make the twists differ from the command), each step by
  RK4 on the continuous model (4) instead of the Euler step (5), with ``xi_bar`` of those
  twists and C_f of that step (:func:`lipschitz_cf_rk4`): what the robot will do, not what
  it is told. A plant
  without such a model (a bag, a log replayed with other plans) gets no approach
  certificate (bound ``no actuation model``).
- *hold* (``||e_hat(k_i)|| <= eps_goal``): V = 0; since ``f(s, 0) = s``, C_f = 1 and
  ``beta_j = eps_trk + j xi_bar(0)`` (``eps_trk_goal`` near the goal); the largest
  ``d <= d_max`` with ``||e_hat(k_i)|| + beta_d <= eps_hold``. Then
  ``||s_true(k) - s*|| <= eps_hold`` on the whole interval: ultimate boundedness, not
  convergence (with ``xi_bar(0) > 0`` nothing certifies convergence to a point). When not
  even d = 1 fits, the approach rule applies. With ``trigger.actuation = "plant"`` and a
  plant that says what it does when sent V = 0 (a redundant arm keeps moving in its null
  space, and the camera with it by a fraction of a pixel), the tube follows that motion's
  rollout instead (:func:`certify_hold_moving`).
- *rest* (``trigger.rest = "hold"``; where no approach certificate holds and the plan
  rests away from s*, its planned motion within the tracker's bound: an unreachable goal,
  a local minimum): the same hold tube, V = 0, with ``||e_hat_j|| + beta_j <= ||e_m|| +
  eps_hold`` (:func:`certify_rest`): the true error stays within ``eps_hold`` of the one
  measured. A periodic controller would plan the same rest at each of those steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from replay.config.scenario import Scenario
from replay.config.ximodel import XiModel
from replay.stack.model import interaction_matrix, predict_with_depths
from replay.stack.residual import tracker_bound, view_figures, xi_bound
from replay.types import F64, Certificate, Plan, StepRecord, TriggerTerms


def _block_norms(p: F64, q: F64, r: F64, t: F64) -> F64:
    """Spectral norms of the 2x2 matrices ``[[p, q], [r, t]]`` (closed form)."""
    a = np.hypot(p + t, q - r)
    b = np.hypot(p - t, q + r)
    return np.asarray(0.5 * (a + b), dtype=float)


def _g_blocks(s: F64, v: F64, z: F64, lam: float) -> tuple[F64, F64, F64, F64]:
    """The entries ``(g11, g12, g21, g22)`` of each point's 2x2 block ``G`` of
    ``d(L V)/ds`` (module docstring) at the features ``s`` [px], depths ``z`` [m]."""
    u, w = s[0::2], s[1::2]
    zz = np.broadcast_to(np.asarray(z, dtype=float), u.shape)
    tz, wx, wy, wz = (float(x) for x in np.asarray(v, dtype=float).reshape(6)[2:])
    return (tz / zz + w * wx / lam - 2.0 * u * wy / lam, u * wx / lam + wz,
            -w * wy / lam - wz, tz / zz + 2.0 * w * wx / lam - u * wy / lam)


def _m_norm(v: F64, lam: float) -> float:
    """``||M||_2`` of the linear part of ``G`` (module docstring) under the twist ``v``."""
    wx, wy = (float(x) for x in np.asarray(v, dtype=float).reshape(6)[3:5])
    m = np.array([[-2 * wy, wx], [wx, 0.0], [0.0, -wy], [-wy, 2 * wx]]) / lam
    return float(np.linalg.norm(m, 2)) if np.any(m) else 0.0


def lipschitz_cf_along_plan(
    s_hat: F64, v: F64, z: F64, lam: float, dt: float, radius: float
) -> float:
    """C_f(j): an upper bound of ``max ||df/ds(s, V_j)||_2`` over ``||s - s_hat|| <= radius``
    (tight version of (10)/(11), Lemma 1; see the module docstring). Exactly 1 at V = 0.

    ``s_hat`` (2n,) [px], ``v`` (6,) [m/s, rad/s], ``z`` (n,) model depths [m],
    ``lam`` [px], ``dt`` [s], ``radius`` [px].
    """
    s = np.asarray(s_hat, dtype=float).reshape(-1)
    g11, g12, g21, g22 = _g_blocks(s, v, z, lam)
    centre = _block_norms(1.0 + dt * g11, dt * g12, dt * g21, 1.0 + dt * g22)
    return float(np.max(centre)) + dt * max(radius, 0.0) * _m_norm(v, lam)


def lipschitz_cf_rk4(s_hat: F64, v: F64, z0: F64, z1: F64, lam: float, dt: float,
                     radius: float) -> float:
    """C_f(j) of the realised rollout's step (:func:`replay.stack.model.realised_step`, RK4
    on ``ds/dt = g(s, t) = L(s, z(t)) V`` with the depths' schedule ``z(t)`` from ``z0`` to
    ``z1`` [m] fixed): an upper bound of its Lipschitz constant over ``||s - s_hat|| <=
    radius`` [px], the schedule's slope ``dz/dt`` taken at each start (as the step does:
    it adds ``dt ||dg/dz|| ||d(dz/dt)/ds||`` per point to ``Lg``, with ``dg_i/dz_i =
    (lam Tx - u Tz, lam Ty - v Tz) / z^2`` and ``d(dz_i/dt)/ds_i = z (wy, -wx) / lam``).
    With ``Lg`` a Lipschitz constant of ``g`` over a region holding every
    stage of every start in the ball, the RK4 map's is at most ``sum_i (dt Lg)^i / i! <=
    exp(dt Lg)`` (each stage adds one factor ``1 + c dt Lg``). ``g``'s Jacobian is block
    diagonal, one 2x2 block per point, affine in the point: ``||G_i(c + delta)|| <=
    ||G_i(c)|| + ||M|| ||delta||`` (the module docstring's ``G`` and ``M``; ``G`` is affine
    in ``1/z``, so its norm is largest at one end of the schedule). The region: the ball
    grown by ``rho`` with ``rho = radius + dt (max_i ||g_i(s_hat)|| + Lg(rho) rho)`` (a stage
    moves a point by at most ``dt`` times the largest ``||g_i||`` there), found by
    iteration; infinite where ``dt Lg`` reaches 1/2 (no bound claimed)."""
    s = np.asarray(s_hat, dtype=float).reshape(-1)
    vv = np.asarray(v, dtype=float).reshape(6)
    u, w = s[0::2], s[1::2]
    tz, wx, wy = (float(x) for x in vv[2:5])
    g_norm, g_lin = 0.0, 0.0
    for z in (np.asarray(z0, dtype=float), np.asarray(z1, dtype=float)):
        g_lin = max(g_lin, float(np.max(_block_norms(*_g_blocks(s, vv, z, lam)))))
        pts = (interaction_matrix(s, np.broadcast_to(z, u.shape), lam) @ vv).reshape(-1, 2)
        g_norm = max(g_norm, float(np.max(np.linalg.norm(pts, axis=1))))
    m_norm = _m_norm(vv, lam)
    z_lo = float(min(np.min(z0), np.min(z1)))
    z_hi = float(max(np.max(z0), np.max(z1)))
    if not z_lo > 0.0:
        return math.inf
    t_norm = math.hypot(float(vv[0]), float(vv[1]))
    u_max = float(np.max(np.hypot(u, w)))

    def lg_of(rho: float) -> float:
        # the schedule's coupling, with the points anywhere in the region
        dg_dz = (lam * t_norm + (u_max + rho) * abs(tz)) / z_lo**2
        return g_lin + m_norm * rho + dt * dg_dz * z_hi * math.hypot(wx, wy) / lam

    r0 = max(radius, 0.0)
    rho = r0
    for _ in range(60):  # rho <- r0 + dt (g + Lg(rho) rho): contracts at about dt Lg
        if dt * lg_of(rho) >= 0.5:
            return math.inf
        nxt = r0 + dt * (g_norm + lg_of(rho) * rho)
        if nxt <= rho * (1.0 + 1e-12):
            break
        rho = nxt
    rho *= 1.0 + 1e-9  # a region that holds the stages, checked below
    if r0 + dt * (g_norm + lg_of(rho) * rho) > rho or dt * lg_of(rho) >= 0.5:
        return math.inf
    return math.exp(dt * lg_of(rho))


def lemma2_step(beta: float, cf: float, xi: float) -> float:
    """One step of Lemma 2, tight version of (12): ``beta_{j+1} = C_f(j) beta_j + xi_bar(V_j)``
    [px]."""
    return cf * beta + xi


#: the certificate bound of an approach trigger whose plant gave no realised twists
NO_ACTUATION = "no actuation model"


@dataclass(frozen=True)
class Tube:
    """The tube along a predicted trajectory: ``beta`` (j = 0..J), ``cf``, ``xi`` (j < J)."""

    beta: tuple[float, ...]
    cf: tuple[float, ...]
    xi: tuple[float, ...]


def tube(states: F64, inputs: F64, z: F64, lam: float, dt: float, model: XiModel,
         beta0: float) -> Tube:
    """Lemma 2 (tight) along ``states[j]`` under ``inputs[j]``, j = 0..len(inputs)-1, with
    ``xi_bar`` over each step's ball (:func:`replay.stack.residual.xi_bound`): ``z`` (n,)
    the depths held (the Euler step (5), :func:`lipschitz_cf_along_plan`), or
    (J+1, n) the depths along the realised rollout (its RK4 step,
    :func:`lipschitz_cf_rk4`) [m]."""
    beta, cfs, xis = [beta0], [], []
    zz = np.asarray(z, dtype=float)
    for j, vj in enumerate(np.asarray(inputs, dtype=float)):
        if zz.ndim == 2:
            cf = lipschitz_cf_rk4(states[j], vj, zz[j], zz[j + 1], lam, dt, beta[-1])
        else:
            cf = lipschitz_cf_along_plan(states[j], vj, zz, lam, dt, beta[-1])
        xi = xi_bound(model, states[j], vj, zz[j] if zz.ndim == 2 else zz, lam, dt, beta[-1])
        cfs.append(cf)
        xis.append(xi)
        beta.append(lemma2_step(beta[-1], cf, xi))
    return Tube(tuple(beta), tuple(cfs), tuple(xis))


def image_slack(states: F64, beta: tuple[float, ...], sc: Scenario) -> tuple[float, ...]:
    """For j = 0..len(beta)-1: the smallest distance [px] of the tube (every feature of
    ``states[j]`` padded by ``beta_j``) to the bounds (7); negative where it leaves them."""
    (u_lo, u_hi), (v_lo, v_hi) = sc.mpc.u_bounds, sc.mpc.v_bounds
    out = []
    for j, b in enumerate(beta):
        u, v = states[j][0::2], states[j][1::2]
        gaps = (u - u_lo, u_hi - u, v - v_lo, v_hi - v)
        out.append(float(min(np.min(g) for g in gaps)) - b)
    return tuple(out)


def cost_lipschitz(err_norm: float, radius: float, weight: float) -> float:
    """A Lipschitz constant of the cost ``weight ||e||^2`` over the ball of ``radius`` [px]
    around an error of norm ``err_norm`` [px]: ``weight (2 ||e|| + radius)`` [cost units
    per px] (module docstring: the change over the ball is at most this times the radius)."""
    return weight * (2.0 * err_norm + max(radius, 0.0))


def decrease_margins(plan: Plan, sc: Scenario, z: F64, terms: TriggerTerms, beta: tuple[float, ...],
                     c_big_f: float, c_e: float, max_p: float, *,
                     eps_next: float) -> tuple[float, ...]:
    """The tight decrease condition (19)/(20) for d = 1..N-1: ``sigma L_Q(m) - rhs(d)`` with
    the tube's terms (module docstring); >= 0 where it holds. ``eps_next`` [px]: the
    tracker's bound on the measurement at ``k_i + d`` that the next plan starts from."""
    t, lam, dt = sc.trigger, sc.camera.focal_px, sc.mpc.dt
    n_h = plan.inputs.shape[0]
    local = t.norm == "squared"
    err = [math.sqrt(float(e.dot(e)))
           for e in plan.states - np.asarray(sc.target.desired_features)]  # ||e_hat_j||
    out = []
    for d in range(1, n_h):
        gamma = [beta[d] + eps_next]
        for j in range(d, n_h):
            cf = lipschitz_cf_along_plan(plan.states[j], plan.inputs[j], z, lam, dt, gamma[-1])
            gamma.append(cf * gamma[-1])
        g_n = gamma[n_h - d]
        if local:
            l_s = sum(cost_lipschitz(err[d + i], g, sc.mpc.q) * g
                      for i, g in enumerate(gamma[: n_h - d]))
            ce = cost_lipschitz(err[n_h], g_n, sc.mpc.p) * g_n
        else:
            l_s = c_big_f * sum(gamma[: n_h - d])
            ce = c_e * g_n
        l_p = terms.l_p[d - 1]
        rhs = ce + l_s + (1.0 / t.B - 1.0) * (l_s + l_p + max_p * t.eps0**2)
        out.append(t.sigma * terms.l_q[d - 1] - rhs)
    return tuple(out)


@dataclass(frozen=True)
class Verdict:
    """The certified rule's answer (see :func:`certify`)."""

    d: int
    certified: bool
    hold: bool
    certificate: Certificate


def certify_hold(plan: Plan, sc: Scenario, model: XiModel, z: F64 | None = None,
                 rest: F64 | None = None, phase: str = "hold") -> Verdict | None:
    """The hold phase (module docstring), or None when it does not apply; ``rest``: the
    twists the plant realises when sent V = 0 (d_max, 6) (its posture motion), with the
    trigger's model depths ``z`` [m]: the tube then follows their rollout
    (:func:`certify_hold_moving`). ``phase = "rest"``: the hold of :func:`certify_rest`,
    away from s*, its bound the measured error plus ``eps_hold``."""
    t = sc.trigger
    s0 = plan.states[0]
    err = float(np.linalg.norm(s0 - np.asarray(sc.target.desired_features)))
    if phase == "hold" and err > t.eps_goal:
        return None
    cap = t.eps_hold if phase == "hold" else err + t.eps_hold
    if rest is not None and z is not None:
        return certify_hold_moving(plan, sc, model, z, rest, cap, phase)
    xi0 = _rest_xi(model, s0, z, sc)
    beta0 = _beta0(model, s0, sc)
    room = cap - err - beta0
    if room < xi0:  # not even d = 1 fits
        return None
    d_fit = int(room // xi0) if xi0 > 0 else t.d_max
    d = max(1, min(t.d_max, d_fit))
    beta = tuple(beta0 + j * xi0 for j in range(d + 1))
    slack = image_slack(np.repeat(s0[None, :], d + 1, axis=0), beta, sc)
    if min(slack) < 0.0:
        return None
    cert = Certificate(phase=phase, bound="d_max" if d == t.d_max else "eps_hold",
                       error_px=err, eps_trk=beta0, beta=beta, cf=(1.0,) * d,
                       xi=(xi0,) * d, image_slack=slack, eps_hold=cap,
                       model=model.digest())
    return Verdict(d=d, certified=True, hold=True, certificate=cert)


def _rest_xi(model: XiModel, s0: F64, z: F64 | None, sc: Scenario) -> float:
    """``xi_bar`` of a step at V = 0 anywhere in the hold's region (within ``eps_hold`` of
    ``s0``) [px]: the remainder's ``xi_bar(0)``, plus the actuation term of a model whose
    robot moves unasked (``twist_error``'s ``w0``), which needs the depths ``z`` [m]."""
    if model.residual != "parts" or not model.twist_error or model.twist_error[0] == 0.0:
        return model.xi_bar(0.0)
    if z is None:
        raise ValueError("a hold under a model with a twist error needs the trigger's depths")
    return xi_bound(model, s0, np.zeros(6), z, sc.camera.focal_px, sc.mpc.dt,
                    radius=sc.trigger.eps_hold)


def certify_hold_moving(plan: Plan, sc: Scenario, model: XiModel, z: F64,
                        rest: F64, cap: float | None = None,
                        phase: str = "hold") -> Verdict | None:
    """The hold with the plant's motion at V = 0 (``rest``, (d_max, 6) [m/s, rad/s]: a
    redundant arm's posture motion, which moves the camera by a fraction of a pixel): the
    tube of Lemma 2 along the rollout of ``rest`` (:func:`realised_rollout`, C_f of its RK4
    step, ``xi_bar`` of its twists); the largest ``d <= d_max`` with ``||e_hat_j|| +
    beta_j <= cap`` (``eps_hold`` unless given) and the tube inside (7) for every
    ``j <= d``; None when not even d = 1 fits."""
    cap = sc.trigger.eps_hold if cap is None else cap
    t, lam, dt = sc.trigger, sc.camera.focal_px, sc.mpc.dt
    seq = np.asarray(rest, dtype=float).reshape(-1, 6)[: t.d_max]
    states, zs = realised_rollout(plan, seq, z, sc)
    s_star = np.asarray(sc.target.desired_features)
    err = float(np.linalg.norm(states[0] - s_star))
    beta0 = _beta0(model, plan.states[0], sc)
    tb = tube(states, seq, zs, lam, dt, model, beta0)
    slack = image_slack(states, tb.beta, sc)
    d = 0
    for j in range(1, len(tb.beta)):
        if float(np.linalg.norm(states[j] - s_star)) + tb.beta[j] > cap or slack[j] < 0:
            break
        d = j
    if d < 1 or slack[0] < 0:
        return None
    cert = Certificate(phase=phase, bound="d_max" if d == t.d_max else "eps_hold",
                       error_px=err, eps_trk=beta0, beta=tb.beta[: d + 1], cf=tb.cf[:d],
                       xi=tb.xi[:d], image_slack=slack[: d + 1], eps_hold=cap,
                       model=model.digest())
    return Verdict(d=d, certified=True, hold=True, certificate=cert)


def plan_at_rest(plan: Plan, sc: Scenario, model: XiModel, realised: F64 | None = None,
                 z: F64 | None = None) -> bool:
    """Whether the plan rests away from s*: the measured error above ``eps_goal`` and the
    features' planned motion over the whole horizon (along the rollout of the plant's
    ``realised`` twists, with the model depths ``z`` [m], where given) within the tracker's
    bound at the trigger, so that no measurement could tell the plan from V = 0."""
    s0 = plan.states[0]
    if float(np.linalg.norm(s0 - np.asarray(sc.target.desired_features))) <= sc.trigger.eps_goal:
        return False
    states = plan.states
    if realised is not None and z is not None:
        states = realised_rollout(plan, realised, z, sc)[0]
    motion = float(np.max(np.linalg.norm(states - s0, axis=1)))
    return motion <= _beta0(model, s0, sc)


def certify_rest(plan: Plan, sc: Scenario, model: XiModel, z: F64, realised: F64 | None,
                 rest: F64 | None) -> Verdict | None:
    """The rest hold (``trigger.rest = "hold"``), or None where it does not apply: where
    the plan rests away from s* (:func:`plan_at_rest`: an unreachable goal, a local
    minimum, where the controller would apply a motion no tracker resolves), V = 0 for the
    largest ``d <= d_max`` whose hold tube keeps ``||e_hat_j|| + beta_j <= ||e_m|| +
    eps_hold`` inside (7) (:func:`certify_hold`, phase ``rest``): the true error stays
    within ``eps_hold`` of the one measured. Ultimate boundedness around where the robot
    rests, not progress: the calls saved are those that would plan the same rest again."""
    if sc.trigger.rest != "hold" or not plan_at_rest(plan, sc, model, realised, z):
        return None
    return certify_hold(plan, sc, model, z, rest, phase="rest")


def _beta0(model: XiModel, s0: F64, sc: Scenario) -> float:
    """The tube's initial radius: the tracker's bound at the measured features ``s0``
    (:func:`replay.stack.residual.tracker_bound`: by view where the model has a table)."""
    return tracker_bound(model, s0, np.asarray(sc.target.desired_features),
                         (sc.mpc.u_bounds, sc.mpc.v_bounds))


def model_z(sc: Scenario, depths: F64 | None, z_star: F64) -> F64:
    """The depths a certificate's model uses at a trigger [m]: the trigger's model depths
    (known or estimated), else z*."""
    if depths is None or not sc.mpc.model_depth:
        return np.asarray(z_star, dtype=float)
    return np.asarray(depths, dtype=float)


def interval_twists(rec: StepRecord) -> F64 | None:
    """The plant's realised twists a trigger's interval follows: those of V = 0 for a hold,
    those of the plan's inputs otherwise (None where the log has none)."""
    hold = rec.decision is not None and rec.decision.hold
    return rec.realised_rest if hold else rec.realised


def realised_rollout(plan: Plan, realised: F64, z: F64, sc: Scenario) -> tuple[F64, F64]:
    """What the robot will do with the plan's inputs: the continuous model (4) rolled by
    RK4 from the plan's first state (the measurement) under the plant's ``realised``
    twists (m, 6), the depths moving from the trigger's model depths ``z`` [m] with them
    (:func:`replay.stack.model.predict_with_depths`): ``(m+1, 2n)`` [px], ``(m+1, n)`` [m]."""
    return predict_with_depths(plan.states[0], z, realised, sc.camera.focal_px, sc.mpc.dt)


def tube_centre(plan: Plan, realised: F64 | None, z: F64, sc: Scenario) -> F64 | None:
    """The approach tube's centre under the plant's realised twists
    (:func:`realised_rollout`'s states), None without them (the plan's states are the
    centre)."""
    return None if realised is None else realised_rollout(plan, realised, z, sc)[0]


def envelope_margins(states: F64, sc: Scenario, beta: tuple[float, ...],
                     beta0: float) -> tuple[float, ...]:
    """The envelope conditions of the approach certificate for d = 1..len(beta)-1, as
    margins [px] (>= 0 where both hold; module docstring): with ``e_m`` the measured error
    at the trigger and ``b = ||e_m|| + beta_0``,

    (i)  ``||e_hat_j|| + beta_j <= max(b, eps_hold)`` for every j <= d, and
    (ii) ``||e_hat_d|| + beta_d <= max(b - sigma (||e_m|| - ||e_hat_d||), eps_hold)``.

    Then the true error stays within ``max(b, eps_hold)`` on the whole interval and its
    certified bound at ``k_i + d`` is below the one at ``k_i`` by ``sigma`` times the
    planned progress: ultimate boundedness (Theorem 2's guarantee) with the tracker's
    error entering once at each end."""
    t = sc.trigger
    err = [float(np.linalg.norm(x)) for x in
           states[: len(beta)] - np.asarray(sc.target.desired_features)]
    b = err[0] + beta0
    cap = max(b, t.eps_hold)
    out, worst_i = [], math.inf
    for d in range(1, len(beta)):
        worst_i = min(worst_i, cap - err[d] - beta[d])
        m_ii = max(b - t.sigma * (err[0] - err[d]), t.eps_hold) - err[d] - beta[d]
        out.append(min(worst_i, m_ii))
    return tuple(out)


def certify_approach(plan: Plan, sc: Scenario, z: F64, terms: TriggerTerms, model: XiModel,
                     consts: tuple[float, float, float],
                     realised: F64 | None = None) -> Verdict:
    """The approach phase (module docstring); ``consts`` = (C_F, C_E, max p);
    ``realised``: the plant's realised twists of the plan's inputs (the tube's centre and
    inputs then are theirs)."""
    lam, dt = sc.camera.focal_px, sc.mpc.dt
    n_h = plan.inputs.shape[0]
    err = float(np.linalg.norm(plan.states[0] - np.asarray(sc.target.desired_features)))
    beta0 = _beta0(model, plan.states[0], sc)
    states, inputs, zs = plan.states, plan.inputs, z
    if realised is not None:
        states, zs = realised_rollout(plan, realised, z, sc)
        inputs = realised
    tb = tube(states, inputs[: n_h - 1], zs, lam, dt, model, beta0)
    slack = image_slack(states, tb.beta, sc)
    # the next measurement's bound: the larger of the two (the next error is not known)
    margins = decrease_margins(plan, sc, z, terms, tb.beta, *consts,
                               eps_next=model.tracker_bound_max)
    if sc.trigger.approach == "envelope":
        margins = envelope_margins(states, sc, tb.beta, beta0)
    ok = [all(s >= 0.0 for s in slack[: d + 1]) and margins[d - 1] >= 0.0
          for d in range(1, n_h)]
    good = [d for d in range(1, n_h) if ok[d - 1]]
    d = max(good) if good else 1
    if good and d == n_h - 1:
        bound = "horizon"
    elif not good:
        bound = "none"
    else:
        bound = "image" if min(slack[: d + 2]) < 0.0 else "decrease"
    cert = Certificate(phase="approach", bound=bound, error_px=err, eps_trk=beta0,
                       beta=tb.beta[: d + 1], cf=tb.cf[:d], xi=tb.xi[:d], margin=margins,
                       image_slack=slack[: d + 1], eps_hold=sc.trigger.eps_hold,
                       model=model.digest())
    return Verdict(d=d, certified=bool(good), hold=False, certificate=cert)


def outside_envelope(plan: Plan, sc: Scenario, z: F64, model: XiModel,
                     realised: F64 | None = None) -> str:
    """Why the trigger's state and plan leave the model's calibration envelope ("" when
    inside, or when the model carries none): the measured error, the plan's largest
    ``||V_j||`` (of the realised twists, when given: the model's inputs), the features'
    distance to (7) and apparent size, the model depths."""
    env = model.calibration
    if env is None:
        return ""
    s0 = plan.states[0]
    err = float(np.linalg.norm(s0 - np.asarray(sc.target.desired_features)))
    twists = plan.inputs if realised is None else realised
    v_norm = float(np.max(np.linalg.norm(twists, axis=1)))
    border, size = view_figures(s0, sc.mpc.u_bounds, sc.mpc.v_bounds)
    zz = np.asarray(z, dtype=float)
    return env.outside(err, v_norm, border, size, (float(zz.min()), float(zz.max())))


def _refused(plan: Plan, sc: Scenario, model: XiModel, bound: str) -> Verdict:
    """d = 1 without a certificate, ``bound`` saying why."""
    err = float(np.linalg.norm(plan.states[0] - np.asarray(sc.target.desired_features)))
    cert = Certificate(phase="approach", bound=bound, error_px=err,
                       eps_trk=_beta0(model, plan.states[0], sc), beta=(), cf=(), xi=(),
                       eps_hold=sc.trigger.eps_hold, model=model.digest())
    return Verdict(d=1, certified=False, hold=False, certificate=cert)


def certify(plan: Plan, sc: Scenario, z: F64, terms: TriggerTerms, model: XiModel,
            consts: tuple[float, float, float], realised: F64 | None = None,
            rest: F64 | None = None) -> Verdict:
    """The ``certified`` rule: outside the model's calibration envelope d = 1 without a
    certificate (bound "outside"); else hold when it applies (along the plant's motion
    at rest, ``rest``, where given), else approach (module docstring), which with
    ``trigger.actuation = "plant"`` needs ``realised``; where no approach certificate
    holds, the rest hold when it applies."""
    if outside_envelope(plan, sc, z, model, realised):
        return _refused(plan, sc, model, "outside")
    hold = certify_hold(plan, sc, model, z, rest)
    if hold is not None:
        return hold
    if sc.trigger.actuation == "plant" and realised is None:
        return _refused(plan, sc, model, NO_ACTUATION)
    approach = certify_approach(plan, sc, z, terms, model, consts, realised)
    if approach.certified:
        return approach
    return certify_rest(plan, sc, model, z, realised, rest) or approach
