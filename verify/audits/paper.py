"""The audits: pure functions ``AuditInput -> AuditResult`` checking a logged run against
the assumptions and results of Section IV of the paper.

Error figures come from the audit tracking (``source = "tracked"``) and, where the log
has it, separately from the true projection (``"ground truth"``). ``C_f``, ``C_F``,
``C_E`` and ``alpha_eps`` come from :func:`replay.stack.trigger.theory` (``C_f`` by (10) for
depth "unknown", (11) for "known", with z* the smallest desired depth); the bounds from
:mod:`replay.stack.constants`. Norms are Euclidean over all 2n coordinates [px].

Choices (documented here, see PAPER-NOTES):

- The disturbance of (8) at step k is the one-step residual
  ``r_k = s_{k+1} - f(s_k, V_k)`` and is listed at step k (it enters ``s_{k+1}``).
- ``V_k`` there is the input the robot *received* (``AuditInput.inputs``: a real robot's
  twist topic, ``/cmd/received``) where the log has it, else the command: the robot moved
  by what it received, not by what a shadow replay computed. Lemma 2 likewise compares the
  run with the prediction under the inputs the robot received: the plan's own
  ``plan.states[j]`` where those are the plan's inputs, else model (5) rolled out from
  ``plan.states[0]`` with the received ones. Which inputs were used is in each audit's
  ``source``, and which ground truth (the simulator, or a bag's camera poses and target)
  too.
- The model ``f`` (5) uses ``z = z*`` for unknown depth; for known depth the depths
  logged at the last trigger (tracked source) or the true depths (ground truth).
- Lemma 2 (12) is checked for ``j = 1..d_i`` (``j = d_i`` is the next trigger's state),
  against ``plan.states[j]``; steps past the end of the run or lost frames are skipped.
- (20) is checked between consecutive triggers with ``d_i = k_{i+1} - k_i`` and
  ``L_Q(d_i - 1)`` from the recomputed (19) terms.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from replay.stack.constants import lemma2_bound, theorem1_xi_bar
from replay.stack.model import nominal_step
from replay.types import F64, Plan, Row, TriggerTerms
from verify.audits.coverage import (
    Coverage,
    coverage,
    entry_text,
    final_text,
    fmt,
    loss_text,
    of_steps,
    step_number,
)
from verify.audits.registry import AUDITS
from verify.audits.result import AuditResult, PhaseTable
from verify.history import AuditInput

if TYPE_CHECKING:  # the trigger theory (CasADi-free, but not needed to import the audits)
    from replay.config.scenario import Scenario
    from replay.stack.trigger import Theory

TermsFn = Callable[[Plan, "Scenario", F64], TriggerTerms]
NAN = float("nan")


def _theory(inp: AuditInput) -> Theory:
    from replay.stack.trigger import theory

    return theory(inp.scenario, inp.z_star)


def _pct(x: list[float] | F64, q: float) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.percentile(a, q)) if a.size else NAN


def feature_sources(inp: AuditInput) -> list[tuple[str, F64, F64]]:
    """The feature sources an audit can use, tracked first, then the ground truth when the
    log has it: ``(label, features (steps, 2n) [px], model depths (steps, n) [m])``. The
    depths are the ones model (5) uses: z* for unknown depth, else the measured ones."""
    n = inp.z_star.size
    unknown = inp.scenario.mpc.depth == "unknown"
    zs = np.broadcast_to(inp.z_star, (inp.steps, n))
    out = [("tracked", inp.audit_features, zs if unknown else inp.model_depths)]
    if inp.truth_features is not None:
        zt = zs if unknown or inp.truth_depths is None else inp.truth_depths
        zt = np.where(np.isfinite(zt), zt, zs)
        out.append(("ground truth", inp.truth_features, zt))
    return out


def _f(inp: AuditInput, s: F64, v: F64, z: F64) -> F64:
    """Nominal model (5) of the scenario [px]."""
    return nominal_step(s, v, z, inp.scenario.camera.focal_px, inp.scenario.mpc.dt)


def _plans(inp: AuditInput) -> list[tuple[int, int, Plan]]:
    """``(k_i, d_i, plan)`` for every trigger interval."""
    out = []
    for k_i, d_i in inp.intervals:
        plan = inp.records[k_i].plan
        if plan is not None:
            out.append((k_i, d_i, plan))
    return out


def _prefix(label: str) -> str:
    return "" if label == "tracked" else "truth_"


def _sources(inp: AuditInput, inputs: bool = True) -> str:
    """The audit's ``source``: the feature sources, the ground truth's origin and (for
    the audits that use them) the inputs."""
    labels = [lbl for lbl, _, _ in feature_sources(inp)]
    text = " + ".join(f"ground truth ({inp.truth_source})" if lbl == "ground truth" else lbl
                      for lbl in labels)
    return f"{text}; inputs: {inp.input_source}" if inputs else text


def _model_depths(inp: AuditInput) -> F64:
    """The depths model (5) of the controller uses at each step (steps, n) [m]."""
    if inp.scenario.mpc.depth == "unknown":
        return np.broadcast_to(inp.z_star, (inp.steps, inp.z_star.size))
    return inp.model_depths


def predicted(inp: AuditInput, k_i: int, plan: Plan, j: int, z: F64) -> F64:
    """``s_hat(k_i+j|k_i)`` under the inputs the robot received [px]: the plan's state where
    the inputs of steps ``k_i..k_i+j-1`` are the plan's (within 1e-12), else model (5)
    from ``plan.states[0]`` with the received inputs (``z``: the model's depths)."""
    u = inp.inputs[k_i:k_i + j]
    if np.allclose(u, plan.inputs[:j], rtol=0.0, atol=1e-12):
        return np.asarray(plan.states[j], dtype=float)
    s = np.asarray(plan.states[0], dtype=float)
    for i in range(j):
        s = _f(inp, s, u[i], z[k_i + i])
    return s


# --- Lemma 2, (12) ---------------------------------------------------------------------


def _lemma2_rows(inp: AuditInput, label: str, feats: F64, cf: float) -> list[Row]:
    xi = inp.scenario.trigger.xi_bar
    rows: list[Row] = []
    z = _model_depths(inp)
    for k_i, d_i, plan in _plans(inp):
        for j in range(1, d_i + 1):
            k = k_i + j
            if k >= inp.steps or j >= plan.states.shape[0] or not np.all(np.isfinite(feats[k])):
                continue
            err = float(np.linalg.norm(feats[k] - predicted(inp, k_i, plan, j, z)))
            bound = lemma2_bound(j, cf, xi)
            rows.append({"k_i": k_i, "d": d_i, "j": j, "step": k, "error_px": err,
                         "bound_px": bound, "ratio": err / bound, "held": err <= bound,
                         "source": label})
    return rows


def audit_lemma2(inp: AuditInput) -> AuditResult:
    """Lemma 2 (12): ``||s_{k_i+j} - s_hat(k_i+j|k_i)|| <= sum_{i<j} C_f^i xi_bar`` [px]
    for every trigger interval and ``j = 1..d_i``, ``s_hat`` under the inputs the robot
    received (:func:`predicted`); tightness ratio = measured / bound."""
    cf = float(_theory(inp).cf)
    numbers: dict[str, float] = {"cf": cf, "xi_bar_px": inp.scenario.trigger.xi_bar}
    all_rows: list[Row] = []
    bad: set[int] = set()
    parts = []
    for label, feats, _ in feature_sources(inp):
        rows = _lemma2_rows(inp, label, feats, cf)
        viol = [r for r in rows if not r["held"]]
        bad.update(int(r["k_i"]) for r in viol)
        p = _prefix(label)
        numbers[p + "checked"] = float(len(rows))
        numbers[p + "violations"] = float(len(viol))
        numbers[p + "max_ratio"] = max((float(r["ratio"]) for r in rows), default=NAN)
        numbers[p + "intervals_violated"] = float(len({r["k_i"] for r in viol}))
        parts.append(f"{label}: {len(viol)} of {len(rows)} open-loop errors above the bound "
                     f"in {len({r['k_i'] for r in viol})} interval(s), max ratio "
                     f"{numbers[p + 'max_ratio']:.3g}" if rows else
                     f"{label}: nothing to check (no step with every feature in an interval)")
        all_rows.extend(rows)
    passed = not bad
    return AuditResult(
        name="lemma2", passed=passed,
        summary=f"Lemma 2 (12), C_f = {cf:.3g}: " + "; ".join(parts),
        numbers=numbers, steps=tuple(sorted(bad)), rows=tuple(all_rows),
        source=_sources(inp))


# --- Assumption ||xi_k|| <= xi_bar, (8) ------------------------------------------------


def one_step_residuals(inp: AuditInput, feats: F64, z: F64) -> tuple[F64, F64]:
    """One-step residuals of model (5) on one source (:func:`feature_sources`): the vectors
    ``s_{k+1} - f(s_k, V_k)`` (steps-1, 2n) and their norms [px] (NaN where a frame is
    lost). ``V_k`` is the input the robot received where the log has it, else the command
    (``AuditInput.inputs``): the robot moved by what it received, not by what a shadow
    replay computed."""
    cmd = inp.inputs
    vec = np.full((max(inp.steps - 1, 0), feats.shape[1]), np.nan)
    for k in range(inp.steps - 1):
        if np.all(np.isfinite(feats[k])) and np.all(np.isfinite(feats[k + 1])):
            vec[k] = feats[k + 1] - _f(inp, feats[k], cmd[k], z[k])
    return vec, np.linalg.norm(vec, axis=1)


def _growth(inp: AuditInput, feats: F64) -> list[float]:
    """Ratios ``e_{j+1} / e_j`` of the j-step open-loop prediction error over the
    trigger intervals (the empirical per-step growth, beside the analytic C_f)."""
    out: list[float] = []
    for k_i, d_i, plan in _plans(inp):
        e = []
        for j in range(1, min(d_i, plan.states.shape[0] - 1, inp.steps - 1 - k_i) + 1):
            e.append(float(np.linalg.norm(feats[k_i + j] - plan.states[j])))
        out.extend(b / a for a, b in itertools.pairwise(e)
                   if np.isfinite(a) and np.isfinite(b) and a > 1e-12)
    return out


def _split(inp: AuditInput, r_trk: F64, r_tru: F64, z_true: F64) -> dict[str, float]:
    """Split the tracked residual into tracker, depth-model and actuation error [px]: the
    depth-model error is model (5) with the true depths (``z_true`` where the truth has
    none) against z*, the actuation error the achieved twist against the input the robot
    received (else the command), both with the true depths."""
    truth = inp.truth_features
    if truth is None:
        return {}
    if inp.truth_depths is not None:
        z_true = np.where(np.isfinite(inp.truth_depths), inp.truth_depths, z_true)
    cmd, ach = inp.inputs, inp.achieved
    zs = inp.z_star
    parts: dict[str, list[float]] = {"tracker": [], "depth": [], "actuation": []}
    for k in range(inp.steps - 1):
        if not np.isfinite(r_trk[k]).all() or not np.isfinite(r_tru[k]).all():
            continue
        parts["tracker"].append(float(np.linalg.norm(r_trk[k] - r_tru[k])))
        f_true_z = _f(inp, truth[k], cmd[k], z_true[k])
        parts["depth"].append(float(np.linalg.norm(f_true_z - _f(inp, truth[k], cmd[k], zs))))
        if ach is not None and np.isfinite(ach[k]).all():
            f_ach = _f(inp, truth[k], ach[k], z_true[k])
            parts["actuation"].append(float(np.linalg.norm(f_ach - f_true_z)))
    out: dict[str, float] = {}
    for name, vals in parts.items():
        out[f"{name}_err_p50_px"] = _pct(vals, 50)
        out[f"{name}_err_p99_px"] = _pct(vals, 99)
    return out


def actuation(inp: AuditInput) -> dict[str, float]:
    """The achieved twist (the truth's camera motion) against the input the robot received
    (else the command), over the steps that have both and move (``||V|| > 1e-9``):
    ``actuation_gain``, the least-squares gain ``g`` of ``V_achieved ~ g V``, and the
    median / p99 of ``||V_achieved - V||`` [m/s, rad/s, stacked]. Empty without an
    achieved twist."""
    ach = inp.achieved
    if ach is None:
        return {}
    u = inp.inputs
    ok = np.all(np.isfinite(ach), axis=1) & (np.linalg.norm(u, axis=1) > 1e-9)
    if not ok.any():
        return {}
    a, v = ach[ok], u[ok]
    err = np.linalg.norm(a - v, axis=1)
    return {"actuation_steps": float(ok.sum()),
            "actuation_gain": float(np.sum(a * v) / np.sum(v * v)),
            "actuation_twist_err_p50": _pct(err, 50), "actuation_twist_err_p99": _pct(err, 99)}


def audit_assumption(inp: AuditInput) -> AuditResult:
    """The disturbance bound of (8): ``||s_{k+1} - f(s_k, V_k)|| <= xi_bar`` [px], with
    ``f`` the nominal model (5). Passed when no tracked residual exceeds xi_bar (no true
    one when no tracked residual could be checked and the log has the ground truth)."""
    xi = inp.scenario.trigger.xi_bar
    numbers: dict[str, float] = {"xi_bar_px": xi, "cf": float(_theory(inp).cf)}
    steps: tuple[int, ...] = ()
    rows: list[Row] = []
    vecs: dict[str, F64] = {}
    for label, feats, z in feature_sources(inp):
        vec, r = one_step_residuals(inp, feats, z)
        vecs[label] = vec
        ok = np.isfinite(r)
        over = np.flatnonzero(ok & (r > xi))
        p = _prefix(label)
        numbers.update({p + "checked": float(ok.sum()), p + "count_over": float(over.size),
                        p + "max_residual_px": float(np.max(r[ok])) if ok.any() else NAN,
                        p + "p99_residual_px": _pct(r[ok], 99),
                        p + "p50_residual_px": _pct(r[ok], 50)})
        g = _growth(inp, feats)
        numbers[p + "growth_median"] = _pct(g, 50)
        numbers[p + "growth_count"] = float(len(g))
        rows.extend({"step": int(k), "residual_px": float(r[k]), "source": label} for k in over)
        if label == "tracked" or not numbers["checked"]:  # nothing tracked: the truth
            steps = tuple(int(k) for k in over)
    numbers["data_xi_bar_max_px"] = numbers["max_residual_px"]
    numbers["data_xi_bar_p99_px"] = numbers["p99_residual_px"]
    numbers["recommended_xi_bar_px"] = numbers["p99_residual_px"]
    if inp.truth_features is not None:
        z_true = feature_sources(inp)[1][2]
        numbers.update(_split(inp, vecs["tracked"], vecs["ground truth"], z_true))
    act = actuation(inp)
    numbers.update(act)
    gain = (f"; achieved / received gain {act['actuation_gain']:.3g}"
            if act and inp.received is not None else "")
    passed = not steps
    return AuditResult(
        name="assumption", passed=passed, summary=_assumption_text(inp, numbers) + gain,
        numbers=numbers, steps=steps, rows=tuple(rows), source=_sources(inp))


def _assumption_text(inp: AuditInput, numbers: dict[str, float]) -> str:
    """The (8) summary: the tracked residuals, how many of the step pairs they cover, and
    the ground truth's when the tracked ones are missing or not all there."""
    xi, pairs = inp.scenario.trigger.xi_bar, max(inp.steps - 1, 0)
    parts = []
    for p, label in (("", "tracked"), ("truth_", "ground truth")):
        n = int(numbers.get(p + "checked", 0))
        if p and (p + "checked" not in numbers or int(numbers["checked"]) == pairs):
            break
        if not n:
            parts.append(f"no {label} one-step residual to check (no two consecutive steps "
                         "with every feature)")
            continue
        cover = "" if n == pairs else f" ({n} of {pairs} step pairs)"
        parts.append(f"{int(numbers[p + 'count_over'])} of {n} {label} one-step residuals "
                     f"above xi_bar = {xi:.3g} px{cover}; max "
                     f"{numbers[p + 'max_residual_px']:.3g} px, p99 "
                     f"{numbers[p + 'p99_residual_px']:.3g} px"
                     + (" (recommended xi_bar)" if not p else ""))
    return "(8): " + "; ".join(parts)


# --- Theorem 1, (17) -------------------------------------------------------------------


def audit_theorem1(inp: AuditInput) -> AuditResult:
    """(17, Theorem 1): admissible ``xi_bar <= (alpha_eps - alpha_Ef) / (C_E C_f^{(N-1)-m}
    sum_{i=0}^{m} C_f^i)`` [px] for each ``m in [0, N-2]``; passed when the assumed
    xi_bar is admissible for every m."""
    th = _theory(inp)
    n_h, xi = inp.scenario.mpc.horizon, inp.scenario.trigger.xi_bar
    adm_all = [theorem1_xi_bar(m, n_h, th.cf, th.c_e, th.a_eps, inp.scenario.trigger.alpha_ef)
               for m in range(0, n_h - 1)]
    rows: list[Row] = [{"m": m, "admissible_xi_bar_px": adm, "admissible": xi <= adm}
                       for m, adm in enumerate(adm_all)]
    ok_m = [m for m, adm in enumerate(adm_all) if xi <= adm]
    numbers = {"assumed_xi_bar_px": xi, "cf": float(th.cf), "c_e": float(th.c_e),
               "admissible_min_px": min(adm_all), "admissible_max_px": max(adm_all),
               "admissible_m_count": float(len(ok_m)),
               "admissible_for_all": float(len(ok_m) == len(rows)),
               "assumed_over_min": xi / min(adm_all)}
    return AuditResult(
        name="theorem1", passed=len(ok_m) == len(rows),
        summary=(f"(17, Theorem 1): admissible xi_bar in [{min(adm_all):.3g}, "
                 f"{max(adm_all):.3g}] px over m = 0..{n_h - 2}; assumed {xi:.3g} px is "
                 f"admissible for m in {ok_m or 'none'}"),
        numbers=numbers, rows=tuple(rows), source="scenario")


# --- Condition (19) and the decrease (20) ----------------------------------------------


def _terms_fn(terms_fn: TermsFn | None) -> TermsFn:
    if terms_fn is not None:
        return terms_fn
    from replay.stack.trigger import trigger_terms

    return trigger_terms


def _terms_mismatch(logged: TriggerTerms | None, t: TriggerTerms) -> bool:
    if logged is None:
        return False
    if tuple(logged.holds) != tuple(t.holds) or len(logged.margin) != len(t.margin):
        return True
    return not np.allclose(logged.margin, t.margin, rtol=1e-6, atol=1e-9)


def _decrease_rows(inp: AuditInput, terms: dict[int, TriggerTerms]) -> list[Row]:
    """(20) between consecutive triggers: ``J*(k_{i+1}) - J*(k_i) <= (sigma-1) L_Q(d_i-1)``."""
    sigma = inp.scenario.trigger.sigma
    ks = sorted(terms)
    rows: list[Row] = []
    for ka, kb in itertools.pairwise(ks):
        pa, pb = inp.records[ka].plan, inp.records[kb].plan
        d, t = kb - ka, terms[ka]
        if pa is None or pb is None or d > len(t.l_q):
            continue
        bound = (sigma - 1.0) * t.l_q[d - 1]
        dj, djn = pb.cost - pa.cost, pb.cost_nominal - pa.cost_nominal
        tol = 1e-9 * max(1.0, abs(pa.cost))
        rows.append({"k_i": ka, "d": d, "certified": bool(t.holds[d - 1]), "bound": bound,
                     "delta_j": dj, "delta_j_nominal": djn, "held_20": dj <= bound + tol,
                     "held_20_nominal": djn <= bound + tol})
    return rows


def audit_condition19(inp: AuditInput, terms_fn: TermsFn | None = None) -> AuditResult:
    """Recompute (19) at each chosen d from the logged plan (``trigger_terms``), count the
    uncertified d and the mismatches with the logged terms, and check the decrease (20)
    on ``plan.cost`` and ``plan.cost_nominal``. Passed when the logged terms agree and
    (20) holds wherever (19) certified the chosen d."""
    fn = _terms_fn(terms_fn)
    terms: dict[int, TriggerTerms] = {}
    uncert, mism, cert_mism = [], [], []
    for k_i, d_i, plan in _plans(inp):
        t = fn(plan, inp.scenario, inp.z_star)
        terms[k_i] = t
        holds = d_i <= len(t.holds) and bool(t.holds[d_i - 1])
        dec = inp.records[k_i].decision
        if not holds:
            uncert.append(k_i)
        if dec is not None and _terms_mismatch(dec.terms, t):
            mism.append(k_i)
        if dec is not None and dec.certified != holds:
            cert_mism.append(k_i)
    rows = _decrease_rows(inp, terms)
    v20 = [int(r["k_i"]) for r in rows if not r["held_20"]]
    v20n = [int(r["k_i"]) for r in rows if not r["held_20_nominal"]]
    v20c = [int(r["k_i"]) for r in rows if r["certified"] and not r["held_20"]]
    v20nc = [int(r["k_i"]) for r in rows if r["certified"] and not r["held_20_nominal"]]
    numbers = {"triggers": float(len(terms)), "uncertified": float(len(uncert)),
               "mismatches": float(len(mism)), "certified_mismatches": float(len(cert_mism)),
               "checked": float(len(rows)), "violations_20": float(len(v20)),
               "violations_20_nominal": float(len(v20n)),
               "violations_20_certified": float(len(v20c)),
               "violations_20_nominal_certified": float(len(v20nc))}
    bad = sorted(set(v20c) | set(mism) | set(cert_mism))
    return AuditResult(
        name="condition19", passed=not bad,
        summary=(f"(19): {len(uncert)} of {len(terms)} chosen d uncertified, {len(mism)} "
                 f"term mismatch(es); (20): {len(v20)} of {len(rows)} violated "
                 f"({len(v20c)} where (19) certified, {len(v20n)} on J without penalty)"),
        numbers=numbers, steps=tuple(bad), rows=tuple(rows), source="log")


# --- Constraints (6), (7) and convergence -----------------------------------------------


def _convergence(c: Coverage, p: str) -> dict[str, float]:
    """Final RMS error [px] (at the last step with every feature: ``final_error_step``),
    first entry into E (||e|| <= eps0) and E_f (e'Pe <= alpha_Ef) (NaN: never), and
    whether the run stays there (lost frames skipped)."""
    key = "final_error_px_" + ("tracked" if p == "" else "truth")
    out = {key: c.final_error_px, f"{p}final_error_step": step_number(c.final_step),
           f"{p}tracked_steps": float(c.tracked)}
    for name in ("E", "Ef"):
        out[f"{p}enter_{name}_step"] = step_number(c.enter[name])
        out[f"{p}stays_{name}"] = float(c.stays[name])
    for i, (left, lost) in enumerate(zip(c.left, c.lost, strict=True), start=1):
        out[f"{p}left_image_step_{i}"] = step_number(left)
        if p == "":
            out[f"lost_step_{i}"] = step_number(lost)
    out[f"{p}target_lost"] = float(c.target_lost)
    return out


def _constraints_text(n_in: int, covs: list[Coverage]) -> str:
    """The summary: (7), the loss and the final error on the ground truth when the log
    has it, else on the tracked features; the tracked figures beside with their counts."""
    head = covs[-1]  # the ground truth when there is one
    trk = covs[0]
    parts = [f"(6): {n_in} step(s) over the input bounds",
             f"(7) on the {'tracked features' if head is trk else head.label}: "
             f"{len(head.out_steps)} of {head.steps} step(s) out of the image bounds"]
    if head is not trk:
        parts[-1] += f" (tracked features: {len(trk.out_steps)})"
    parts.append(loss_text(covs[::-1]))
    if of_steps(trk):
        parts.append(f"tracked: {of_steps(trk)}")
    parts.append(final_text(head))
    if head is not trk:
        parts.append(final_text(trk))
    parts.append(entry_text(head))
    return "; ".join(p for p in parts if p)


def audit_constraints(inp: AuditInput) -> AuditResult:
    """Input bounds (6) ``|V_j| <= V_bar_j`` on the executed commands, image bounds (7)
    on the features (audit tracking and truth), a lost target (a feature out of the image
    bounds, or lost by the tracker until the end) and convergence to E and E_f."""
    m = inp.scenario.mpc
    bad_in = np.flatnonzero(np.any(np.abs(inp.commands) > np.asarray(m.v_max) + 1e-9, axis=1))
    numbers: dict[str, float] = {"input_violations": float(bad_in.size)}
    bad = set(int(k) for k in bad_in)
    rows: list[Row] = [{"step": int(k), "kind": "input (6)", "source": "log"} for k in bad_in]
    covs = []
    for label, feats, _ in feature_sources(inp):
        c = coverage(inp, label, feats)
        covs.append(c)
        p = _prefix(label)
        numbers[p + "feature_violations"] = float(len(c.out_steps))
        numbers.update(_convergence(c, p))
        bad.update(c.out_steps)
        bad.update(k for k in c.lost if k is not None)
        rows.extend({"step": k, "kind": "features (7)", "source": label} for k in c.out_steps)
        rows.extend({"step": k, "kind": f"feature {i} lost", "source": label}
                    for i, k in enumerate(c.lost, start=1) if k is not None)
    return AuditResult(
        name="constraints", passed=not bad, summary=_constraints_text(int(bad_in.size), covs),
        numbers=numbers, steps=tuple(sorted(bad)), rows=tuple(rows),
        source=_sources(inp, inputs=False))


# --- Where the guarantee is void, and the phases ----------------------------------------


def audit_void_guarantee(inp: AuditInput) -> AuditResult:
    """Triggers where no guarantee applies: ``d > 1`` granted while the plan missed the
    terminal set (9d) (Theorem 1 assumes ``s_hat(k+N-1|k-1) in E_f``), and every
    decision flagged uncertified ((19) failed at the chosen d, so (20) says nothing)."""
    void: list[int] = []
    unc: list[int] = []
    rows: list[Row] = []
    for k, r in enumerate(inp.records):
        if not r.triggered or r.decision is None:
            continue
        met = r.plan.terminal_met if r.plan is not None else False
        if r.decision.d > 1 and not met:
            void.append(k)
            rows.append({"step": k, "d": r.decision.d, "reason": "d > 1, (9d) not met"})
        if not r.decision.certified:
            unc.append(k)
            rows.append({"step": k, "d": r.decision.d, "reason": "uncertified"})
    n_tr = len(inp.triggers)
    numbers = {"triggers": float(n_tr), "void_d_count": float(len(void)),
               "uncertified_count": float(len(unc)),
               "uncertified_frac": len(unc) / n_tr if n_tr else NAN}
    return AuditResult(
        name="void_guarantee", passed=not void and not unc,
        summary=(f"{len(void)} d > 1 granted with (9d) not met, {len(unc)} of {n_tr} "
                 "triggers uncertified"),
        numbers=numbers, steps=tuple(sorted(set(void) | set(unc))), rows=tuple(rows),
        source="log")


def _reduction(triggers: list[int], lo: int, hi: int) -> tuple[float, float]:
    n = sum(1 for k in triggers if lo <= k < hi)
    return float(n), (1.0 - n / (hi - lo)) if hi > lo else NAN


def phase_table(inp: AuditInput) -> PhaseTable:
    """Trigger reduction against periodic, ``1 - triggers / steps``, over the whole run,
    the transient (before first entering E, audit tracking) and the converged phase, and
    the histogram of d. Not an audit: there is nothing to pass or fail. A phase without
    steps has no reduction (NaN in ``numbers``, said in words in the summary)."""
    cov = coverage(inp, "audit tracking", inp.audit_features)
    k_e = cov.enter["E"]
    split = k_e if k_e is not None else inp.steps
    trig = list(inp.triggers)
    numbers: dict[str, float] = {"steps": float(inp.steps), "enter_E_step": step_number(k_e)}
    for name, lo, hi in (("", 0, inp.steps), ("transient_", 0, split),
                         ("converged_", split, inp.steps)):
        n, red = _reduction(trig, lo, hi)
        numbers.update({f"{name}steps": float(hi - lo), f"{name}triggers": n,
                        f"{name}reduction": red})
    ds = [d for _, d in inp.intervals]
    rows = tuple[Row, ...]({"d": d, "count": ds.count(d)} for d in sorted(set(ds)))
    return PhaseTable(summary=_phase_text(numbers, cov), numbers=numbers, rows=rows)


def _phase_text(numbers: dict[str, float], cov: Coverage) -> str:
    parts = [f"reduction vs periodic {fmt(numbers['reduction'], '.1%')} overall"]
    for name in ("transient", "converged"):
        n = int(numbers[f"{name}_steps"])
        parts.append(f"{fmt(numbers[f'{name}_reduction'], '.1%')} {name} ({n} steps)" if n
                     else f"no {name} phase")
    where = f"audit tracking, {of_steps(cov)}" if of_steps(cov) else "audit tracking"
    k_e = cov.enter["E"]
    entry = "E never entered" if k_e is None else f"E entered at step {k_e}"
    return ", ".join(parts) + f"; {entry} ({where})"


def run_audits(inp: AuditInput, names: Sequence[str] | None = None) -> dict[str, AuditResult]:
    """The audits of the registry (:data:`verify.audits.registry.AUDITS`; ``names`` to pick
    some) on one history, by name."""
    out = {}
    for name in names or AUDITS.names():
        res = AUDITS.get(name)(inp)
        out[name] = res if res.name == name else dataclasses.replace(res, name=name)
    return out
