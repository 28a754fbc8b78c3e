"""Audits of the ``certified`` policy's certificates (:mod:`replay.stack.certify`), pure
functions of an :class:`~verify.history.AuditInput`.

- ``certificates``: at every j of every certified interval, the measured open-loop error
  ``||s(k_i+j) - s_hat(k_i+j|k_i)||`` against the logged ``beta_j`` (held / violated /
  tightness = error / bound). ``s_hat`` is the plan's prediction under the inputs that
  ran (in the hold phase V = 0, so ``s_hat = s(k_i)`` as measured). From the truth the
  bound is ``beta_j``; from the audit tracking it is ``beta_j`` plus the tracker's bound at
  that frame (the measured end carries the tracker's error too).
- ``xi_model``: the model ``xi_bar(s, V)`` (:mod:`replay.stack.residual`) against every
  one-step residual (coverage, worst excess, per coordinate), from the truth where the log
  has it; with tracked features only against ``xi_bar`` plus the tracker's bound at both
  ends. A model from its parts also gets each part's coverage from the truth (depth,
  actuation, remainder; :func:`replay.stack.calibrate_parts.parts_coverage`): which part
  a violation breaks.
- ``image_bounds``: (7) on the true features (else the tracked ones) at every step.
- ``hold``: in the hold phase, the true error ``||s_true - s*||`` within ``eps_hold``.
- ``approach``: the approach triggers certified, those also meeting the tight decrease
  (19)/(20), the share outside the model's calibration envelope, and no skip without a
  certificate.

A violated certificate names the step, j, the bound and the measurement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from replay.config.scenario import TUBE_POLICIES
from replay.config.ximodel import XiModel
from replay.engine.summary import uncertified_skip
from replay.stack.calibrate import Coverage, coverage, one_step_residuals
from replay.stack.calibrate_parts import PartsCoverage, Truth, parts_coverage
from replay.stack.certify import decrease_margins, interval_twists, model_z, tube_centre
from replay.stack.residual import tracker_bounds, xi_bounds
from replay.stack.trigger import theory
from replay.types import F64, HOLD_PHASES, Certificate, Row
from verify.audits.result import AuditResult
from verify.errors import VerifyError
from verify.history import AuditInput


def _certified(inp: AuditInput) -> list[tuple[int, int, Certificate]]:
    out = []
    for k_i, d_i in inp.intervals:
        dec = inp.records[k_i].decision
        if dec is not None and dec.certificate is not None:
            out.append((k_i, d_i, dec.certificate))
    return out


def _predicted(inp: AuditInput, k_i: int, j: int, cert: Certificate) -> F64:
    plan = inp.records[k_i].plan
    if plan is None:  # intervals() lists triggers with a plan only
        raise VerifyError(f"step {k_i}: a certified trigger without a plan")
    rec = inp.records[k_i]
    twists = interval_twists(rec)
    if cert.phase in HOLD_PHASES and twists is None:
        return np.asarray(plan.states[0], dtype=float)
    centre = tube_centre(plan, twists, model_z(inp.scenario, rec.depths, inp.z_star),
                         inp.scenario)
    states = plan.states if centre is None else centre
    row: F64 = states[min(j, states.shape[0] - 1)]
    return row


def _sources(inp: AuditInput) -> list[tuple[str, F64]]:
    out = [("tracked", inp.audit_features)]
    if inp.truth_features is not None:
        out.append(("ground truth", inp.truth_features))
    return out


def certificate_rows(inp: AuditInput, model: XiModel | None = None) -> list[Row]:
    """One row per (interval, j, source): error, bound, held, ratio. The tracked end's
    error bound: the model's tracker bound at that frame (by view) where ``model`` is
    given, at least the trigger's ``eps_trk``."""
    rows: list[Row] = []
    sc = inp.scenario
    pads = np.full(inp.steps, 0.0)
    if model is not None:
        pads = tracker_bounds(model.scaled(sc.camera.width), inp.audit_features,
                              np.asarray(sc.target.desired_features),
                              (sc.mpc.u_bounds, sc.mpc.v_bounds))
    for k_i, d_i, cert in _certified(inp):
        for label, feats in _sources(inp):
            for j in range(1, min(d_i, len(cert.beta) - 1) + 1):
                k = k_i + j
                if k >= inp.steps or not np.all(np.isfinite(feats[k])):
                    continue
                pad = max(cert.eps_trk, float(np.nan_to_num(pads[k]))) if label == "tracked" \
                    else 0.0
                err = float(np.linalg.norm(feats[k] - _predicted(inp, k_i, j, cert)))
                bound = cert.beta[j] + pad
                rows.append({"k_i": k_i, "d": d_i, "j": j, "step": k, "phase": cert.phase,
                             "error_px": err, "bound_px": bound, "held": err <= bound,
                             "ratio": err / bound if bound > 0 else float("inf"),
                             "source": label})
    return rows


def audit_certificates(inp: AuditInput, model: XiModel | None = None) -> AuditResult:
    """The tube radii ``beta_j`` of every certified interval (module docstring)."""
    rows = certificate_rows(inp, model)
    numbers: dict[str, float] = {"intervals": float(len(_certified(inp)))}
    parts, bad = [], []
    # `violations`: the (trigger, j) whose bound fails from any source (tracked or truth)
    numbers["violations"] = float(len({(r["k_i"], r["j"]) for r in rows if not r["held"]}))
    # split: those a skip (d > 1) relied on, and the one-step claims of d = 1 triggers
    numbers["skip_violations"] = float(len({(r["k_i"], r["j"]) for r in rows
                                            if not r["held"] and int(r["d"]) > 1}))
    numbers["d1_violations"] = numbers["violations"] - numbers["skip_violations"]
    for label, _ in _sources(inp):
        mine = [r for r in rows if r["source"] == label]
        viol = [r for r in mine if not r["held"]]
        p = "tracked_" if label == "tracked" else "truth_"
        numbers.update({p + "checked": float(len(mine)), p + "violations": float(len(viol)),
                        p + "max_ratio": max((float(r["ratio"]) for r in mine),
                                            default=float("nan"))})
        first = (f"; first at step {viol[0]['step']} (trigger {viol[0]['k_i']}, j = "
                 f"{viol[0]['j']}): {viol[0]['error_px']:.4g} px > bound "
                 f"{viol[0]['bound_px']:.4g} px") if viol else ""
        parts.append(f"{label}: {len(viol)} of {len(mine)} violated, max ratio "
                     f"{numbers[p + 'max_ratio']:.3g}{first}")
        bad.extend(viol)
    return AuditResult(name="certificates", passed=not bad,
                       summary=("tube radii beta_j: " + "; ".join(parts)
                                + f" ({numbers['skip_violations']:.0f} a skip relied on, "
                                  f"{numbers['d1_violations']:.0f} at d = 1)"),
                       numbers=numbers,
                       steps=tuple(sorted({int(r["step"]) for r in bad})), rows=tuple(rows),
                       source=" + ".join(lbl for lbl, _ in _sources(inp)))


@dataclass(frozen=True)
class XiCoverage:
    """A model against one log's one-step residuals: the whole model's coverage, what it
    was measured from, and each part's (a model from its parts, with the truth)."""

    coverage: Coverage
    source: str
    parts: PartsCoverage | None


def xi_coverage(inp: AuditInput, model: XiModel) -> XiCoverage:
    """The model (at the log's image width) against every one-step residual of the
    certificate's own model: its twists and depths (module docstring, ``xi_model``)."""
    sc = inp.scenario
    m = model.scaled(sc.camera.width)
    z, cmds = inp.certificate_depths, inp.model_inputs
    lam, dt = sc.camera.focal_px, sc.mpc.dt
    fine = sc.trigger.actuation == "plant"  # the realised rollout's step, not (5)
    truth = inp.truth_features is not None
    feats = inp.truth_features if inp.truth_features is not None else inp.audit_features
    res = one_step_residuals(feats, cmds, z, lam, dt, fine)
    n = res.shape[0]
    bound = xi_bounds(m, feats[:-1], cmds[:n], z[:n], lam, dt)
    source = "ground truth"
    if not truth:  # both measured ends carry the tracker's error
        trk = tracker_bounds(m, feats, np.asarray(sc.target.desired_features),
                             (sc.mpc.u_bounds, sc.mpc.v_bounds))
        bound, source = bound + trk[:-1] + trk[1:], "tracked (xi_bar + eps_trk at both ends)"
    parts = None
    if m.residual == "parts" and truth and inp.truth_depths is not None:
        parts = parts_coverage(m, Truth(feats, cmds, inp.achieved, z, inp.truth_depths), lam,
                               dt, fine)
    return XiCoverage(coverage(bound, res), source, parts)


def audit_xi_model(inp: AuditInput, model: XiModel) -> AuditResult:
    """The disturbance model against every one-step residual (module docstring)."""
    xc = xi_coverage(inp, model)
    cov = xc.coverage
    numbers = {"checked": float(cov.checked), "inside": cov.inside,
               "violations": float(round(cov.checked * (1.0 - cov.inside))),
               "worst_excess_px": cov.worst_excess_px, "worst_step": float(cov.worst_step),
               "per_coordinate_min": min(cov.per_coordinate, default=float("nan"))}
    passed = cov.checked == 0 or cov.worst_excess_px <= 0.0
    parts = ""
    pc = xc.parts
    if pc is not None:  # which part a residual outside the model breaks
        numbers.update({"depth_inside": pc.depth_inside,
                        "actuation_inside": pc.actuation_inside,
                        "remainder_inside": pc.remainder_inside})
        parts = (f"; parts inside: depth {pc.depth_inside:.4f}, actuation "
                 f"{pc.actuation_inside:.4f}, remainder {pc.remainder_inside:.4f}")
    digest = model.scaled(inp.scenario.camera.width).digest()
    return AuditResult(name="xi_model", passed=passed,
                       summary=(f"xi_bar model {digest}: {cov.inside:.4%} of "
                                f"{cov.checked} one-step residuals inside, worst excess "
                                f"{cov.worst_excess_px:.3g} px at step {cov.worst_step}; per "
                                f"coordinate >= {numbers['per_coordinate_min']:.4%}{parts}"),
                       numbers=numbers, steps=(cov.worst_step,) if not passed else (),
                       source=xc.source)


def audit_image_bounds(inp: AuditInput) -> AuditResult:
    """(7) at every step on the true features (else the tracked ones)."""
    feats, label = _sources(inp)[-1][1], _sources(inp)[-1][0]
    (u_lo, u_hi), (v_lo, v_hi) = inp.scenario.mpc.u_bounds, inp.scenario.mpc.v_bounds
    ok = np.all(np.isfinite(feats), axis=1)
    u, v = feats[:, 0::2], feats[:, 1::2]
    inside = (u >= u_lo).all(1) & (u <= u_hi).all(1) & (v >= v_lo).all(1) & (v <= v_hi).all(1)
    out = np.flatnonzero(ok & ~inside)
    return AuditResult(name="image_bounds", passed=out.size == 0,
                       summary=f"(7) on {label} features: {out.size} of {int(ok.sum())} steps "
                               "outside" + (f", first at step {out[0]}" if out.size else ""),
                       numbers={"checked": float(ok.sum()), "outside": float(out.size),
                                "violations": float(out.size)},
                       steps=tuple(int(k) for k in out), source=label)


def audit_hold(inp: AuditInput) -> AuditResult:
    """In the hold phase the true (else tracked) error within eps_hold at every step (at
    a rest hold, within the bound it certified: the measured error plus eps_hold)."""
    label, feats = _sources(inp)[-1]
    s_star = np.asarray(inp.scenario.target.desired_features)
    bad, worst, ratio, n, rests = [], 0.0, 0.0, 0, 0
    for k_i, d_i, cert in _certified(inp):
        if cert.phase not in HOLD_PHASES:
            continue
        rests += cert.phase == "rest"
        for k in range(k_i, min(k_i + d_i + 1, inp.steps)):
            if not np.all(np.isfinite(feats[k])):
                continue
            e = float(np.linalg.norm(feats[k] - s_star))
            n += 1
            worst, ratio = max(worst, e), max(ratio, e / cert.eps_hold)
            if e > cert.eps_hold:
                bad.append((k, e, cert.eps_hold))
    first = f"; first at step {bad[0][0]}: {bad[0][1]:.4g} > {bad[0][2]:.4g} px" if bad else ""
    rest = (f" ({rests} rest hold(s): bound the measured error + eps_hold)" if rests else "")
    return AuditResult(name="hold", passed=not bad,
                       summary=(f"hold phase on {label} features: {len(bad)} of {n} steps "
                                f"above the certified bound{rest}, max error {worst:.4g} px, "
                                f"max ratio to the bound {ratio:.3g}{first}"),
                       numbers={"checked": float(n), "violations": float(len(bad)),
                                "max_error_px": worst, "max_ratio": ratio,
                                "rest_holds": float(rests)},
                       steps=tuple(k for k, _, _ in bad), source=label)


def _strict_decrease(inp: AuditInput, k_i: int, d: int, cert: Certificate,
                     model: XiModel) -> bool:
    """Whether the tight decrease (19)/(20) of ``replay.stack.certify`` also holds at the
    certified d of an approach certificate (the stricter of the two approach rules)."""
    rec = inp.records[k_i]
    if rec.plan is None or rec.decision is None or rec.decision.terms is None:
        return False
    sc = inp.scenario
    th = theory(sc, inp.z_star)
    z = model_z(sc, rec.depths, inp.z_star)
    n_h = rec.plan.inputs.shape[0]
    if len(cert.beta) <= d:
        return False
    beta = (*cert.beta[: d + 1], *([cert.beta[d]] * (n_h - d)))  # only beta_d enters at d
    margins = decrease_margins(rec.plan, sc, z, rec.decision.terms, beta, th.c_big_f, th.c_e,
                               th.max_p, eps_next=model.tracker_bound_max)
    return d - 1 < len(margins) and margins[d - 1] >= 0.0


def audit_approach(inp: AuditInput, model: XiModel) -> AuditResult:
    """The approach triggers: how many carry a certificate, how many of those also meet the
    tight decrease (19)/(20) (the stricter certificate), and the share of triggers outside
    the model's calibration envelope (no skip granted there). Passes when no trigger that
    skipped steps (d > 1) lacks a certificate."""
    m = model.scaled(inp.scenario.camera.width)
    n_trig = approach = certified = strict = outside = bad = 0
    for k_i, _ in inp.intervals:
        dec = inp.records[k_i].decision
        if dec is None:
            continue
        n_trig += 1
        bad += uncertified_skip(inp.records[k_i])
        cert = dec.certificate
        if cert is None or cert.phase != "approach":
            continue
        approach += 1
        outside += cert.bound == "outside"
        if dec.certified:
            certified += 1
            strict += _strict_decrease(inp, k_i, int(dec.d), cert, m)
    share = outside / n_trig if n_trig else 0.0
    return AuditResult(
        name="approach", passed=bad == 0,
        summary=(f"{certified} of {approach} approach triggers certified, {strict} of them "
                 f"also by the tight decrease (19)/(20); {outside} of {n_trig} triggers "
                 f"({share:.1%}) outside the calibration envelope; {bad} skip(s) without a "
                 "certificate"),
        numbers={"approach": float(approach), "certified": float(certified),
                 "strict_decrease": float(strict), "outside": float(outside),
                 "outside_share": share, "skips_without_certificate": float(bad)},
        steps=(), source="trace")


def certified_audits(inp: AuditInput, model: XiModel | None) -> dict[str, AuditResult]:
    """The audits of this module for a certified run (``model``: the xi model used)."""
    out = [audit_certificates(inp, model), audit_image_bounds(inp), audit_hold(inp)]
    if model is not None:
        out += [audit_approach(inp, model), audit_xi_model(inp, model)]
    return {a.name: a for a in out}


def policy_audits(inp: AuditInput, model: XiModel | None = None) -> dict[str, AuditResult]:
    """The certificate audits of a ``certified`` run (``model``: else the log's xi model),
    nothing for the other policies."""
    if inp.scenario.trigger.policy not in TUBE_POLICIES:
        return {}
    return certified_audits(inp, model if model is not None else inp.scenario.xi_model)
