"""Trigger policies: how many inputs of a plan run open loop before the next VTA + OCP.

Condition (19) of the paper, with the trigger at k_i, the plan's predicted errors
``e_j = s_hat(k_i+j|k_i) - s*`` (j = 0..N) and inputs ``V_j = V*(k_i+j|k_i)`` (j = 0..N-1),
for each candidate ``d in [1, N-1]`` and ``m = d - 1`` (exact indices, PAPER-NOTES item 2):

- ``L_S(m) = C_F * sum_{i=0}^{N-(m+2)} C_f^i * xi_bar`` (N-m-1 terms);
- ``L_P(m) = max(p, r) * sum_{i=0}^{N-(m+2)} nu([e; V]_{1+i+m})``, i.e. j = m+1 .. N-1,
  the norm of the stacked vector (item 3);
- ``L_Q(m) = min(q, r) * sum_{i=-1}^{m-1} nu(e_{1+i})``, i.e. j = 0 .. m;
- ``rhs(d) = C_E C_f^{N-d} xi_bar + L_S(m) + (1/B - 1)(L_S(m) + L_P(m) + max(p) eps0^2)``;
- (19) holds at d when ``margin(d) = sigma L_Q(m) - rhs(d) >= 0``; then (20)
  ``J*(k_{i+1}) - J*(k_i) <= (sigma - 1) L_Q(m)`` is guaranteed.

``nu`` is the norm choice (item 6): ``literal`` (``||x||``, as printed) or ``squared``
(``||x||^2``, which Lemma 3's quadratic lower bound needs; the default of our scenarios).

The policies (item 1) choose d from these terms; they are registered in
:data:`replay.policy.POLICIES` (the built-ins in :mod:`replay.stack.policies`).
:class:`TriggerPolicy` computes the terms and both readings (``d_largest``, ``d_first``)
for every decision, asks the policy for d, and certifies d when (19) holds there. Inputs
run open loop as V*(k_i + j | k_i) for j = 0 .. d-1 (item 7).

``certified`` and ``event`` (registered too) decide from the whole plan instead: the
tube-based rule of :mod:`replay.stack.certify` (approach and hold phases, tight Lipschitz
constants along the plan, the disturbance model ``xi_bar(V)``); their decisions carry a
:class:`~replay.types.Certificate`, and in the hold phase V = 0.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from replay.config.scenario import TUBE_POLICIES, Scenario
from replay.config.ximodel import XiModel
from replay.errors import ConfigError
from replay.policy import make_policy, parse_policy
from replay.stack.constants import (
    alpha_eps,
    geometric_sum,
    lipschitz_cE,
    lipschitz_cF,
    lipschitz_cf_known,
    lipschitz_cf_unknown,
)
from replay.types import F64, Decision, Plan, TriggerTerms


@dataclass(frozen=True)
class Theory:
    """The constants of Section IV for one scenario."""

    cf: float  # C_f, (10) or (11)
    c_big_f: float  # C_F, (14)
    c_e: float  # C_E, Assumption 3
    a_eps: float  # alpha_eps, Assumption 4
    max_p: float
    max_pr: float  # max(p_1..p_2n, r_1..r_6)
    min_qr: float  # min(q_1..q_2n, r_1..r_6)


def theory(sc: Scenario, z_star: F64) -> Theory:
    """C_f (by the scenario's depth case, z* = the smallest desired depth), C_F, C_E, alpha_eps."""
    m, t = sc.mpc, sc.trigger
    u_bar = max(abs(b) for b in m.u_bounds)
    v_bar = max(abs(b) for b in m.v_bounds)
    cf_fn = lipschitz_cf_known if m.model_depth else lipschitz_cf_unknown
    cf = cf_fn(m.dt, m.v_max, u_bar, v_bar, sc.camera.focal_px, float(np.min(z_star)))
    r = (m.r_trans, m.r_rot)
    return Theory(
        cf=cf,
        c_big_f=lipschitz_cF(len(z_star), u_bar, v_bar, [m.q]),
        c_e=lipschitz_cE(t.eps0, [m.p]),
        a_eps=alpha_eps(t.eps0, [m.p]),
        max_p=m.p,
        max_pr=max(m.p, *r),
        min_qr=min(m.q, *r),
    )


def _nu(x: F64, norm: str) -> float:
    n = math.sqrt(float(x.dot(x)))  # np.linalg.norm of a real vector, the same bits
    return n * n if norm == "squared" else n


def trigger_terms(plan: Plan, sc: Scenario, z_star: F64, th: Theory | None = None) -> TriggerTerms:
    """Every term of (19) for d = 1..N-1 from a plan (see the module docstring)."""
    th = th or theory(sc, z_star)
    t = sc.trigger
    n_h = plan.inputs.shape[0]
    err = plan.states - np.asarray(sc.target.desired_features)
    xi = t.xi_bar
    rows: dict[str, list[float]] = {k: [] for k in ("lq", "ls", "lp", "ce", "rhs", "margin")}
    ds = tuple(range(1, n_h))
    # each ||.|| once, and every sum left to right as the formula reads (the prefix sums
    # of l_q by accumulation, which adds in that order): the same bits as the formula
    nu_e = [_nu(err[j], t.norm) for j in range(n_h)]
    ev = np.empty((n_h, err.shape[1] + plan.inputs.shape[1]))
    ev[:, :err.shape[1]], ev[:, err.shape[1]:] = err[:n_h], plan.inputs
    nu_ev = [_nu(row, t.norm) for row in ev]  # each row as np.concatenate gave it
    sum_e = list(itertools.accumulate(nu_e))
    for d in ds:
        m = d - 1
        l_s = th.c_big_f * geometric_sum(th.cf, n_h - m - 1) * xi
        l_p = th.max_pr * sum(nu_ev[m + 1:n_h])
        l_q = th.min_qr * sum_e[m]
        ce = th.c_e * th.cf ** (n_h - d) * xi
        rhs = ce + l_s + (1.0 / t.B - 1.0) * (l_s + l_p + th.max_p * t.eps0**2)
        for key, val in zip(rows, (l_q, l_s, l_p, ce, rhs, t.sigma * l_q - rhs), strict=True):
            rows[key].append(val)
    margin = tuple(rows["margin"])
    return TriggerTerms(
        d=ds,
        l_q=tuple(rows["lq"]),
        l_s=tuple(rows["ls"]),
        l_p=tuple(rows["lp"]),
        ce_term=tuple(rows["ce"]),
        rhs=tuple(rows["rhs"]),
        margin=margin,
        holds=tuple(mg >= 0.0 for mg in margin),
    )


def readings(terms: TriggerTerms) -> tuple[int, int]:
    """(d_largest, d_first): the two readings of "which d" (PAPER-NOTES item 1)."""
    held = [d for d, h in zip(terms.d, terms.holds, strict=True) if h]
    d_largest = max(held) if held else 1
    d_first = 0
    for h in terms.holds:
        if not h:
            break
        d_first += 1
    return d_largest, max(d_first, 1)


def count_ties(terms: TriggerTerms, sigma: float, tie_eps: float) -> int:
    """Candidates whose margin is within ``tie_eps`` (relative to the terms' size) of 0."""
    n = 0
    for lq, rhs, mg in zip(terms.l_q, terms.rhs, terms.margin, strict=True):
        if abs(mg) <= tie_eps * max(1.0, abs(sigma * lq), abs(rhs)):
            n += 1
    return n


class TriggerPolicy:
    """(plan, configuration) -> :class:`Decision` for one policy name (of the registry)."""

    def __init__(self, policy: str, sc: Scenario, z_star: F64) -> None:
        self.spec = parse_policy(policy, "policy")
        self.policy = str(self.spec)
        self.scenario = sc
        self.z_star = np.asarray(z_star, dtype=float)
        self.theory = theory(sc, self.z_star)
        self.impl = make_policy(self.spec, sc.mpc.horizon)
        tube = self.spec.name in TUBE_POLICIES
        self.xi_model = certified_model(sc, self.policy) if tube else None

    def decide(self, plan: Plan, depths: F64 | None = None,
               realised: F64 | None = None, rest: F64 | None = None) -> Decision:
        """Decide d from the plan; every reading and every term of (19) goes in.
        ``depths``: the measured depths the plan used (known-depth model) [m];
        ``realised``: the plant's realised twists for the plan's inputs, ``rest``: for
        V = 0 (the certified policies with ``trigger.actuation = "plant"``) [m/s, rad/s]."""
        sc = self.scenario
        terms = trigger_terms(plan, sc, self.z_star, self.theory)
        d_largest, d_first = readings(terms)
        if self.xi_model is not None:
            return self._certified(plan, depths, (realised, rest), terms,
                                   (d_largest, d_first), self.xi_model)
        d = self.impl.choose(terms)
        if not 1 <= d <= sc.mpc.horizon:
            raise ConfigError(f"policy '{self.policy}' chose d = {d}, outside [1, N = "
                              f"{sc.mpc.horizon}]")
        certified = d <= len(terms.holds) and terms.holds[d - 1]
        return Decision(
            d=d,
            policy=self.policy,
            certified=bool(certified),
            d_largest=d_largest,
            d_first=d_first,
            ties=count_ties(terms, sc.trigger.sigma, sc.trigger.tie_eps),
            terms=terms,
        )

    def _certified(self, plan: Plan, depths: F64 | None,
                   actuation: tuple[F64 | None, F64 | None], terms: TriggerTerms,
                   readings: tuple[int, int], model: XiModel) -> Decision:
        from replay.stack.certify import certify, model_z

        sc, th = self.scenario, self.theory
        d_largest, d_first = readings
        z = model_z(sc, depths, self.z_star)
        v = certify(plan, sc, z, terms, model, (th.c_big_f, th.c_e, th.max_p), *actuation)
        return Decision(d=v.d, policy=self.policy, certified=v.certified, d_largest=d_largest,
                        d_first=d_first, ties=0, terms=terms, hold=v.hold,
                        certificate=v.certificate)


def scaled_model_note(sc: Scenario) -> str | None:
    """A note when a tube policy runs its xi model at another image width than it was
    calibrated at (:meth:`XiModel.scaled`), else None."""
    if parse_policy(sc.trigger.policy, "policy").name not in TUBE_POLICIES \
            or sc.xi_model is None or sc.xi_model.width == sc.camera.width:
        return None
    w0, w = sc.xi_model.width, sc.camera.width
    return (f"xi model calibrated at {w0} px wide images, scaled to {w} px (every pixel "
            f"figure x{w / w0:g}): a tracker's error does not scale with the image (the "
            "dots' rasterisation stays), so its certificates may not hold; stibvs-verify "
            "audit checks them, and stibvs-verify calibrate on a run at this width fits "
            "a model that belongs to it")


def certified_model(sc: Scenario, policy: str = "certified") -> XiModel:
    """The scenario's xi model at its image width; a one-line error naming ``policy`` when
    it has none."""
    if sc.xi_model is None:
        raise ConfigError(f"scenario '{sc.name}': policy '{policy}' needs an xi model "
                          "(trigger.xi_model in the scenario, or --xi-model FILE)")
    model: XiModel = sc.xi_model
    return model.scaled(sc.camera.width)
