"""What stands in the way of an approach-phase certificate, measured on a recorded run.

A certificate that the closed loop still converges over an open-loop interval of d steps
(the decrease (19)/(20), or any other decrease of the error) needs the *planned* progress
over the interval to exceed what the bounds cannot exclude: the tracker's error at the
trigger and the model's one-step deviation, accumulated over the interval. This module
measures the three terms on a run with ground truth, as pure functions of its history:

- :func:`residual_sources`: the one-step residual of the true features per ||V|| bin, under
  the policy's model (commanded V, the model's depths: z* for unknown depth), with the true
  depths (commanded V), and with the achieved twist and the true depths. The first minus
  the second is the depth model's share, the second minus the third the actuation's (the
  robot not realising the commanded twist: rate limits, inverse kinematics), the third is
  what the Euler step (5) itself leaves.
- :func:`progress_rows`: at the approach triggers (tracked error above ``trigger.eps_goal``),
  grouped by error band: the planned progress per step (the plan's decrease of ||e_hat||
  over its N-1 inputs, divided by N-1), the true one-step residual, the xi model's bound at
  the plan's first input, and the tracker's error; with the share of triggers whose planned
  progress per step exceeds the model's bound (a necessary condition for any decrease
  certificate: with less, a tube around the plan cannot exclude that the error grew).
- :func:`tracker_error`: the tracker's error at rest split into its bias (the mean over the
  frames) and its jitter (the spread about that mean): a bias makes the true error settle
  at about its size while the tracked error goes to zero.

- :func:`goal_modes`: why the planned progress is small near the goal, from the scenario
  alone: the gains of the nominal model (5) at the goal (the singular values of
  ``dt L(s*, z*)``, pixels of motion a step per unit input along each principal input
  direction) and the moduli of the closed-loop eigenvalues of the LQ controller of the
  scenario's weights on the controllable subspace (the rule of :mod:`replay.stack.weights`,
  here with the scenario's q, r): the error left near the goal lies in the weakly
  controllable directions, which the MPC closes by a small fraction a step.

``python -m verify.workflows.limits LOG...`` prints them as Markdown tables.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from replay.config.scenario import Scenario
from replay.config.ximodel import XiModel
from replay.stack.calibrate import one_step_residuals
from replay.stack.certify import model_z
from replay.stack.model import interaction_matrix
from replay.stack.residual import xi_bound
from replay.stack.weights import solve_dare
from replay.types import F64
from verify.analysis.calibrate import model_depths
from verify.errors import VerifyError
from verify.history import AuditInput

V_EDGES = (0.0, 1e-3, 1e-2, 0.1, 0.5, np.inf)  # ||V|| bins [m/s, rad/s]
E_EDGES = (30.0, 3.0, 1.0)  # error bands [px], above eps_goal: > 30, 3-30, 1-3, eps_goal-1
REST_V = 1e-3  # "at rest": ||V|| below this [m/s, rad/s]


@dataclass(frozen=True)
class SourceRow:
    """One ||V|| bin of :func:`residual_sources` (residual norms [px], 0.99 quantile)."""

    v_lo: float
    v_hi: float
    n: int
    motion_p50_px: float  # median true one-step feature motion ||s_{k+1} - s_k||
    model_p99_px: float  # the policy's model: commanded V, the model's depths
    true_depth_p99_px: float  # commanded V, the true depths
    achieved_p99_px: float  # the achieved twist, the true depths (NaN: not logged)
    achieved_ratio_p50: float  # median ||V_achieved|| / ||V_commanded|| (NaN: not logged)


@dataclass(frozen=True)
class ProgressRow:
    """One error band of :func:`progress_rows` (medians over its approach triggers)."""

    e_lo: float
    e_hi: float
    triggers: int
    progress_px: float  # planned decrease of ||e_hat|| per step [px/step]
    residual_px: float  # true one-step residual at the trigger's step [px]
    xi_bar_px: float  # the xi model's bound at the plan's first input [px]
    tracker_px: float  # tracker error ||s_tracked - s_true|| at the trigger [px]
    share_progress_above_xi: float  # triggers with progress > xi_bar, fraction


@dataclass(frozen=True)
class TrackerError:
    """The tracker's error over the frames at rest [px]."""

    frames: int
    bias_px: float  # ||mean(s_tracked - s_true)||
    jitter_px: float  # RMS of ||(s_tracked - s_true) - mean||
    max_px: float  # max ||s_tracked - s_true||


def _truth(inp: AuditInput) -> tuple[F64, F64]:
    if inp.truth_features is None or inp.truth_depths is None:
        raise VerifyError("the run has no ground truth: the limits need true features and depths")
    return inp.truth_features, inp.truth_depths


def _norms(r: F64) -> F64:
    return np.asarray(np.linalg.norm(r, axis=1), dtype=float)


def _q(x: F64, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.quantile(x, q)) if x.size else float("nan")


def _model_residuals(inp: AuditInput, truth: F64) -> F64:
    """||s_{k+1} - f(s_k, V_k)|| of the true features under the policy's model [px]."""
    sc = inp.scenario
    return _norms(one_step_residuals(truth, np.nan_to_num(inp.commands), model_depths(inp),
                                     sc.camera.focal_px, sc.mpc.dt))


def residual_sources(inp: AuditInput) -> list[SourceRow]:
    """The one-step residual of the true features by source, per ||V|| bin (module doc)."""
    truth, depths = _truth(inp)
    sc = inp.scenario
    lam, dt = sc.camera.focal_px, sc.mpc.dt
    cmds = np.nan_to_num(inp.commands)
    achieved = inp.achieved
    r_model = _model_residuals(inp, truth)
    r_depth = _norms(one_step_residuals(truth, cmds, depths, lam, dt))
    nan = np.full_like(r_model, np.nan)
    r_ach = (nan if achieved is None
             else _norms(one_step_residuals(truth, np.nan_to_num(achieved), depths, lam, dt)))
    vn = _norms(cmds[:-1])
    ratio = nan if achieved is None else _norms(achieved[:-1]) / np.where(vn > 0, vn, np.nan)
    motion = _norms(np.diff(truth, axis=0))
    rows = []
    for lo, hi in itertools.pairwise(V_EDGES):
        sel = (vn >= lo) & (vn < hi)
        if not np.any(sel):
            continue
        rows.append(SourceRow(lo, hi, int(sel.sum()), _q(motion[sel], 0.5),
                              _q(r_model[sel], 0.99), _q(r_depth[sel], 0.99),
                              _q(r_ach[sel], 0.99), _q(ratio[sel], 0.5)))
    return rows


def progress_rows(inp: AuditInput, model: XiModel) -> list[ProgressRow]:
    """Planned progress against the bounds at the approach triggers, per error band."""
    truth, _ = _truth(inp)
    sc = inp.scenario
    s_star = np.asarray(sc.target.desired_features)
    resid = _model_residuals(inp, truth)
    per: dict[int, list[tuple[float, float, float, float]]] = {}
    bands = (np.inf, *E_EDGES, sc.trigger.eps_goal)
    for k, rec in enumerate(inp.records):
        if rec.plan is None or not rec.triggered:
            continue
        states = np.asarray(rec.plan.states, dtype=float)
        err = _norms(states - s_star)
        if err[0] <= sc.trigger.eps_goal:
            continue
        steps = max(states.shape[0] - 2, 1)  # the N-1 inputs an interval can use
        progress = (err[0] - err[steps]) / steps
        z = model_z(sc, rec.depths, inp.z_star)
        xi = xi_bound(model, states[0], np.asarray(rec.plan.inputs[0], dtype=float), z,
                      sc.camera.focal_px, sc.mpc.dt)
        trk = float(np.linalg.norm(states[0] - truth[k]))
        band = next(i for i in range(len(bands) - 1) if bands[i + 1] < err[0] <= bands[i])
        r_k = float(resid[k]) if k < resid.size else float("nan")  # the last step has none
        per.setdefault(band, []).append((progress, r_k, xi, trk))
    rows = []
    for band in sorted(per):
        a = np.asarray(per[band])
        rows.append(ProgressRow(bands[band + 1], bands[band], a.shape[0], _q(a[:, 0], 0.5),
                                _q(a[:, 1], 0.5), _q(a[:, 2], 0.5), _q(a[:, 3], 0.5),
                                float(np.mean(a[:, 0] > a[:, 2]))))
    return rows


def tracker_error(inp: AuditInput) -> TrackerError | None:
    """The tracker's bias and jitter over the frames at rest (||V|| < REST_V); None when no
    frame is at rest (a controller that keeps answering the tracker's noise never is)."""
    truth, _ = _truth(inp)
    err = inp.audit_features - truth
    rest = (_norms(np.nan_to_num(inp.commands)) < REST_V) & np.all(np.isfinite(err), axis=1)
    if not np.any(rest):
        return None
    e = err[rest]
    mean = e.mean(axis=0)
    return TrackerError(int(rest.sum()), float(np.linalg.norm(mean)),
                        float(np.sqrt(np.mean(_norms(e - mean) ** 2))), float(_norms(e).max()))


@dataclass(frozen=True)
class GoalModes:
    """:func:`goal_modes`: gains [px a step per m/s or rad/s] and |eigenvalues| [-], both
    sorted from the largest gain / the fastest mode; ``half_life_steps`` of the slowest."""

    gains_px: tuple[float, ...]
    closed_loop: tuple[float, ...]
    half_life_steps: float


def goal_modes(sc: Scenario, z_star: F64) -> GoalModes:
    """The nominal model's gains at the goal and the LQ closed loop of the scenario's
    weights (module docstring): ``B = dt L(s*, z*)`` (2n x 6), ``B_r = U'B`` on range(B),
    ``K`` of the DARE with ``Q = q I``, ``R = diag(r_trans I3, r_rot I3)``, and the
    eigenvalues of ``I - B_r K``."""
    m = sc.mpc
    b = m.dt * interaction_matrix(np.asarray(sc.target.desired_features), z_star,
                                  sc.camera.focal_px)
    u, sv, _ = np.linalg.svd(b, full_matrices=False)
    b_r = u.T @ b
    rr = np.diag([m.r_trans] * 3 + [m.r_rot] * 3)
    p_r = solve_dare(np.eye(b_r.shape[0]), b_r, m.q * np.eye(b_r.shape[0]), rr)
    k = np.linalg.solve(rr + b_r.T @ p_r @ b_r, b_r.T @ p_r)
    ev = np.sort(np.abs(np.linalg.eigvals(np.eye(b_r.shape[0]) - b_r @ k)))
    slow = float(ev[-1])
    half = float(np.log(0.5) / np.log(slow)) if 0.0 < slow < 1.0 else float("inf")
    return GoalModes(tuple(float(x) for x in sv), tuple(float(x) for x in ev), half)


def _fmt(x: float) -> str:
    return "-" if not np.isfinite(x) else f"{x:.3g}"


def markdown(name: str, sources: Sequence[SourceRow], progress: Sequence[ProgressRow],
             trk: TrackerError | None, modes: GoalModes | None = None) -> str:
    """The measurements of one run as Markdown."""
    out = [f"**{name}**", "",
           "| ‖V‖ bin | steps | true motion p50 [px] | residual p99, policy's model [px] "
           "| with true depths [px] | with achieved twist and true depths [px] "
           "| achieved / commanded, p50 |",
           "|---|---|---|---|---|---|---|"]
    out += [f"| {r.v_lo:g}-{r.v_hi:g} | {r.n} | {_fmt(r.motion_p50_px)} | "
            f"{_fmt(r.model_p99_px)} | {_fmt(r.true_depth_p99_px)} | {_fmt(r.achieved_p99_px)} | "
            f"{_fmt(r.achieved_ratio_p50)} |"
            for r in sources]
    out += ["", "| tracked error band [px] | approach triggers | planned progress [px/step] "
            "| true residual [px] | xi_bar(V) [px] | tracker error [px] | progress > xi_bar |",
            "|---|---|---|---|---|---|---|"]
    out += [f"| {r.e_lo:g}-{r.e_hi:g} | {r.triggers} | {_fmt(r.progress_px)} | "
            f"{_fmt(r.residual_px)} | {_fmt(r.xi_bar_px)} | {_fmt(r.tracker_px)} | "
            f"{100 * r.share_progress_above_xi:.0f} % |" for r in progress]
    if trk is None:
        out += ["", f"Tracker error at rest: no tracked frame with ||V|| < {REST_V:g}, so its "
                "bias cannot be split from its jitter here.", ""]
    else:
        out += ["", f"Tracker error at rest ({trk.frames} frames): bias {trk.bias_px:.3f} px, "
                f"jitter {trk.jitter_px:.3f} px RMS, max {trk.max_px:.3f} px.", ""]
    if modes is not None:
        out += ["Near the goal: the gains of dt L(s*, z*) [px a step per m/s or rad/s] are "
                + ", ".join(f"{g:.3g}" for g in modes.gains_px)
                + "; the LQ closed loop of the scenario's weights has |eigenvalues| "
                + ", ".join(f"{e:.4g}" for e in modes.closed_loop)
                + f" (the slowest halves its error in {modes.half_life_steps:.0f} steps).", ""]
    return "\n".join(out)
