"""``stibvs-verify calibrate``: fit the certified policy's disturbance model on training
logs and measure its coverage on held-out logs (:mod:`replay.stack.calibrate` does the maths).

The model carries its calibration envelope (the ranges of the training rows, replay's
``Envelope``) and, from logs run with the paper's box, the realisable input box ``v_real``
fitted from commanded vs achieved twists (``replay.stack.calibrate.fit_input_box``).
Residuals hold the model depths over an interval when the depths vary (estimated or known
depth), as a certificate does.

Logs with ground truth are calibrated from the truth (every training log must have it for
that); otherwise from the growth of the j-step open-loop error (tracked features only).
Coverage is from the truth where a held-out log has it (``||r_true|| <= xi_bar(V)``), else
from the tracked residuals against ``xi_bar(V) + 2 eps_trk`` (both ends are measured).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np

from replay.config.ximodel import XiModel
from replay.stack.calibrate import (
    calibration_envelope,
    coverage,
    fit_from_growth,
    fit_from_truth,
    fit_input_box,
    one_step_residuals,
)
from replay.types import F64, Row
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
               "commands": inp.model_inputs, "z": model_depths(inp)}[what]
        if arr is None:
            raise VerifyError(f"a training log has no {what} features")
        parts.extend([arr, np.full((1, arr.shape[1]), np.nan)])
    return np.vstack(parts)




def fit_logs(inputs: Sequence[AuditInput], quantile: float, margin: float) -> XiModel:
    """The model from the training logs' histories (module docstring)."""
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
    """Coverage of the model on one log (module docstring), at the log's image width."""
    sc = inp.scenario
    m = model.scaled(sc.camera.width)
    # the depths a certificate's model uses at each step: the trigger's, moved along the
    # realised rollout inside an interval with trigger.actuation = "plant"
    lam, dt, z, cmds = sc.camera.focal_px, sc.mpc.dt, inp.certificate_depths, inp.model_inputs
    fine = sc.trigger.actuation == "plant"  # the realised rollout's step, not (5)
    if inp.truth_features is not None:
        res = one_step_residuals(inp.truth_features, cmds, z, lam, dt, fine)
        cov, source = coverage(m, cmds, res), "ground truth"
    else:
        res = one_step_residuals(inp.audit_features, cmds, z, lam, dt, fine)
        padded = m.model_copy(update={"xi0": m.xi0 + 2.0 * m.eps_trk})
        cov, source = coverage(padded, cmds, res), "tracked (xi_bar + 2 eps_trk)"
    noise: dict[str, float] = {}
    if inp.truth_features is not None:
        n = np.linalg.norm(inp.audit_features - inp.truth_features, axis=1)
        n = n[np.isfinite(n)]
        noise = {"tracker_inside": float(np.mean(n <= m.eps_trk)) if n.size else float("nan"),
                 "tracker_worst_excess_px": float(np.max(n) - m.eps_trk) if n.size else 0.0}
    return {"source": source, **asdict(cov), **noise}


def calibrate(paths: Sequence[str | Path], holdout: Sequence[str | Path], quantile: float,
              margin: float) -> tuple[XiModel, dict[str, Row]]:
    """Fit on ``paths``; coverage per held-out log (and on the training logs, marked)."""
    if not 0.0 < quantile <= 1.0:
        raise VerifyError(f"--quantile {quantile} is out of range (0, 1]")
    if margin < 0.0:
        raise VerifyError(f"--margin {margin} must be >= 0")
    train = [load_history(p).input for p in paths]
    model = fit_logs(train, quantile, margin)
    cov: dict[str, Row] = {}
    for p, inp in [*zip(paths, train, strict=True), *((h, None) for h in holdout)]:
        inp = inp or load_history(p).input
        cov[str(p)] = {"role": "holdout" if inp not in train else "training",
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
    for p, c in cov.items():
        lines.append(f"coverage on {c['role']} {p} (scenario {c['scenario']}, seed {c['seed']}, "
                     f"{c['policy']}; {c['source']}): {c['inside']:.5f} of "
                     f"{c['checked']} one-step residuals inside, worst excess "
                     f"{c['worst_excess_px']:.3g} px")
    return "\n".join(lines)
