"""``stibvs-verify calibrate``: fit the certified policy's disturbance model on training
logs and measure its coverage on held-out logs (:mod:`replay.stack.calibrate` does the maths).

The model carries its calibration envelope (the ranges of the training rows, replay's
``Envelope``) and, from logs run with the paper's box, the realisable input box ``v_real``
fitted from commanded vs achieved twists (``replay.stack.calibrate.fit_input_box``).
Residuals hold the model depths over an interval when the depths vary (estimated or known
depth), as a certificate does.

Logs with ground truth are calibrated from the truth (every training log must have it for
that); otherwise from the growth of the j-step open-loop error (tracked features only).
From the truth, by default, ``xi_bar(s, V)`` is fitted from its parts (depth error,
actuation error, remainder: ``residual = "parts"``, :mod:`replay.stack.calibrate_parts`;
``"norm"``: one fit of ``||V||``). ``eps_trk`` is one figure by default; ``eps_trk =
"view"`` tabulates it by view. That is not the default: the tracker's error depends on
more than the two figures of a view, and a table from one scenario under-covers another
(the paper model's table covers 20 % of the border scenario's frames, its one figure
99.75 %; docs/certified-policy.md).

Coverage is from the truth where a held-out log has it (``||r_true|| <= xi_bar(s, V)``,
and each part against its own bound), else from the tracked residuals against
``xi_bar`` plus the tracker's bound at both ends (both ends are measured).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from replay.config.ximodel import XiModel
from replay.stack.calibrate import (
    calibration_envelope,
    fit_from_growth,
    fit_from_truth,
    fit_input_box,
)
from replay.stack.calibrate_parts import Truth, fit_parts, fit_view_table
from replay.stack.residual import tracker_bounds
from replay.types import F64, Row
from verify.audits.certificates import xi_coverage
from verify.errors import VerifyError
from verify.history import AuditInput
from verify.load import load_history


def model_depths(inp: AuditInput) -> F64:
    """The depths the policy's model uses at each step (z* for unknown depth) [m]."""
    if inp.scenario.mpc.depth == "unknown":
        return np.broadcast_to(inp.z_star, (inp.steps, inp.z_star.size)).copy()
    return inp.model_depths


def _stack(inputs: Sequence[AuditInput], what: str) -> F64:
    """Arrays of several logs joined by a NaN row (no residual spans two logs)."""
    parts = []
    for inp in inputs:
        arr = {"tracked": inp.audit_features, "truth": inp.truth_features,
               "commands": inp.model_inputs, "z": model_depths(inp),
               "achieved": inp.achieved, "z_true": inp.truth_depths}[what]
        if arr is None:
            raise VerifyError(f"a training log has no {what} features")
        parts.extend([arr, np.full((1, arr.shape[1]), np.nan)])
    return np.vstack(parts)




def _truth(inputs: Sequence[AuditInput]) -> Truth:
    """The training logs' arrays for the parts' fits, joined by NaN rows."""
    ach = None
    if all(inp.achieved is not None for inp in inputs):
        ach = _stack(inputs, "achieved")
    return Truth(_stack(inputs, "truth"), np.nan_to_num(_stack(inputs, "commands")), ach,
                 _stack(inputs, "z"), _stack(inputs, "z_true"))


def _forms(inputs: Sequence[AuditInput], residual: str | None, eps_trk: str | None,
           names: Sequence[str] = ()) -> tuple[str, str]:
    """The residual model's and the tracker bound's forms: the requested ones, else
    ``parts`` where every log has ground truth (features and depths) and ``global``
    (module docstring); ``names``: the logs' paths, for the error."""
    lacking = [i for i, inp in enumerate(inputs)
               if inp.truth_features is None or inp.truth_depths is None]
    truth = not lacking
    for flag, value, want in (("--residual", residual, "parts"), ("--eps-trk", eps_trk, "view")):
        if value == want and not truth:
            i = lacking[0]
            name = names[i] if i < len(names) else f"training log {i + 1}"
            raise VerifyError(f"{name}: no ground truth (features and depths), which "
                              f"{flag} {want} needs; use {flag} "
                              f"{'norm' if want == 'parts' else 'global'}")
    return residual or ("parts" if truth else "norm"), eps_trk or "global"


def fit_logs(inputs: Sequence[AuditInput], quantile: float, margin: float,
             residual: str | None = None, eps_trk: str | None = None,
             names: Sequence[str] = ()) -> XiModel:
    """The model from the training logs' histories (module docstring); ``residual``
    ("parts" / "norm") and ``eps_trk`` ("view" / "global"): the forms (None: by the data,
    :func:`_forms`); ``names``: the logs' paths (for errors)."""
    residual, eps_trk = _forms(inputs, residual, eps_trk, names)
    widths = {inp.scenario.camera.width for inp in inputs}
    if len(widths) != 1:
        raise VerifyError(f"training logs of different image widths {sorted(widths)}")
    sc = inputs[0].scenario
    lam, dt, width = sc.camera.focal_px, sc.mpc.dt, sc.camera.width
    cmds, z = _stack(inputs, "commands"), _stack(inputs, "z")
    cmds = np.nan_to_num(cmds)
    tracked, s_star = _stack(inputs, "tracked"), np.asarray(sc.target.desired_features)
    if all(inp.truth_features is not None for inp in inputs):
        # eps_trk_goal is fitted on the frames a hold can start from: tracked error within
        # the scenario's trigger.eps_goal (ours; the bound is used nowhere else); the
        # residuals hold the model depths over an interval (N - 1 steps), as a certificate does
        goal = (s_star, sc.trigger.eps_goal)
        lags = sc.mpc.horizon - 1 if sc.mpc.model_depth else 1
        # with the plant's realised twists the certificate moves the depths over its
        # interval (replay.stack.certify.realised_rollout): so do the residuals
        moving = sc.trigger.actuation == "plant"
        model = fit_from_truth(tracked, _stack(inputs, "truth"), cmds, z, lam, dt, width,
                               quantile, margin, goal, lags, moving)
        if residual == "parts":
            model = fit_parts(_truth(inputs), model, lam, dt, lags, moving)
        if eps_trk == "view":
            model = fit_view_table(tracked, _stack(inputs, "truth"),
                                   (sc.mpc.u_bounds, sc.mpc.v_bounds), model)
    else:
        model = fit_from_growth(tracked, cmds, z, lam, dt, width, quantile, margin)
    env = calibration_envelope(tracked, cmds, z, s_star, (sc.mpc.u_bounds, sc.mpc.v_bounds))
    return model.model_copy(update={"envelope": env.values, "v_real": realisable_box(inputs)})


def realisable_box(inputs: Sequence[AuditInput]) -> tuple[float, ...]:
    """The realisable input box fitted from the logs' commanded vs achieved twists
    (:func:`replay.stack.calibrate.fit_input_box`, against the paper's box ``v_max``);
    empty when a log has no achieved twists or ran another input set than the box (the
    box of a run inside a fitted set says nothing about the robot's own limits)."""
    if any(inp.achieved is None or inp.scenario.mpc.input_set != "box" for inp in inputs):
        return ()
    cmds = np.vstack([inp.commands for inp in inputs])
    ach = np.vstack([inp.achieved for inp in inputs if inp.achieved is not None])
    return fit_input_box(cmds, np.nan_to_num(ach), np.asarray(inputs[0].scenario.mpc.v_max))


def log_coverage(model: XiModel, inp: AuditInput) -> Row:
    """Coverage of the model on one log (module docstring), at the log's image width: the
    audit ``xi_model``'s measurement (:func:`verify.audits.certificates.xi_coverage`) and
    the tracker's bound against its error where the log has the truth."""
    sc = inp.scenario
    m = model.scaled(sc.camera.width)
    xc = xi_coverage(inp, model)
    out: Row = {"source": xc.source, **asdict(xc.coverage)}
    if inp.truth_features is not None:
        n = np.linalg.norm(inp.audit_features - inp.truth_features, axis=1)
        trk = tracker_bounds(m, inp.audit_features, np.asarray(sc.target.desired_features),
                             (sc.mpc.u_bounds, sc.mpc.v_bounds))
        ok = np.isfinite(n)
        out["tracker_inside"] = float(np.mean(n[ok] <= trk[ok])) if ok.any() else float("nan")
        out["tracker_worst_excess_px"] = float(np.max(n[ok] - trk[ok])) if ok.any() else 0.0
    if xc.parts is not None:
        out.update({f"part_{k}": v for k, v in asdict(xc.parts).items()})
    return out


def calibrate(paths: Sequence[str | Path], holdout: Sequence[str | Path], quantile: float,
              margin: float, residual: str | None = None,
              eps_trk: str | None = None) -> tuple[XiModel, dict[str, Row]]:
    """Fit on ``paths`` (:func:`fit_logs`); coverage per held-out log (and on the training
    logs, marked)."""
    if not 0.0 < quantile <= 1.0:
        raise VerifyError(f"--quantile {quantile} is out of range (0, 1]")
    if margin < 0.0:
        raise VerifyError(f"--margin {margin} must be >= 0")
    train = [load_history(p).input for p in paths]
    model = fit_logs(train, quantile, margin, residual, eps_trk, [str(p) for p in paths])
    cov: dict[str, Row] = {}
    named = {str(p) for p in paths}  # a training log named again as held out: once
    rest = [(h, None) for h in holdout if str(h) not in named]
    for p, got in [*zip(paths, train, strict=True), *rest]:
        inp = got if got is not None else load_history(p).input
        cov[str(p)] = {"role": "training" if got is not None else "holdout",
                       "scenario": inp.scenario.name, "seed": inp.scenario.run.seed,
                       "policy": inp.scenario.trigger.policy,
                       "revision": inp.meta.get("git_revision", "unknown"),
                       **log_coverage(model, inp)}
    return model, cov


def header(model: XiModel, argv: Sequence[str], paths: Sequence[str | Path],
           cov: dict[str, Row]) -> str:
    """The comment header of the written model: how it was made and what it covers."""
    lines = ["Disturbance model of the certified policy (replay/config/ximodel.py), made by:",
             "  stibvs-verify " + " ".join(argv),
             f"source: {model.source}; quantile {model.quantile}; margin {model.margin}",
             "training logs: " + ", ".join(str(p) for p in paths)]
    for p in paths:
        c = cov[str(p)]
        lines.append(f"  {p}: scenario {c['scenario']}, seed {c['seed']}, {c['policy']}, "
                     f"recorded at git revision {c['revision']}")
    env = model.calibration
    if env is not None:
        lines.append(f"calibration envelope (no skip outside it): error <= {env.error_px:.4g} px, "
                     f"||V|| <= {env.v_norm:.4g}, border >= {env.border_px:.4g} px, size "
                     f"{env.size_px[0]:.4g}..{env.size_px[1]:.4g} px, depth "
                     f"{env.depth_m[0]:.4g}..{env.depth_m[1]:.4g} m")
    if model.v_real:
        lines.append("realisable input box fitted from commanded vs achieved twists "
                     f"(mpc.v_real): {list(model.v_real)}")
    if model.eps_trk_goal >= 0.0:
        lines.append(f"eps_trk_goal is fitted on the frames within trigger.eps_goal = "
                     f"{model.goal_radius:g} px of s* (the frames a hold starts from)")
    if model.residual == "parts":
        lines.append(f"xi_bar(s, V) from its parts (replay/stack/residual.py): depth_rel "
                     f"{model.depth_rel:.4g}, twist_error {_fmt(model.twist_error)}, remainder "
                     f"{model.xi0:.4g} + {model.k1:.4g} |V| + {model.k2:.4g} |V|^2 px")
    if model.eps_view:
        lines.append(f"eps_trk by view: border bins from {list(model.view_border)} px, size "
                     f"bins from {list(model.view_size)} px (rows: border; -1: no data)")
    for p, c in cov.items():
        lines.append(f"coverage on {c['role']} {p} (scenario {c['scenario']}, seed {c['seed']}, "
                     f"{c['policy']}; {c['source']}): {c['inside']:.5f} of "
                     f"{c['checked']} one-step residuals inside, worst excess "
                     f"{c['worst_excess_px']:.3g} px" + parts_line(c))
    return "\n".join(lines)


def _fmt(x: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]" if x else "none"


def parts_line(c: Row) -> str:
    """The per-part and tracker coverage of a coverage row, as a clause ("" without)."""
    out = []
    if "part_depth_inside" in c:
        out.append(f"depth {float(c['part_depth_inside']):.4f}, actuation "
                   f"{float(c['part_actuation_inside']):.4f}, remainder "
                   f"{float(c['part_remainder_inside']):.4f}")
    if "tracker_inside" in c:
        out.append(f"tracker {float(c['tracker_inside']):.4f}")
    return ("; parts inside: " + ", ".join(out)) if out else ""
