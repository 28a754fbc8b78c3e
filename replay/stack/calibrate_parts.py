"""Calibrate the residual model from its parts and the tracker's bound by view
(:mod:`replay.stack.residual` says what they bound), and measure each part's coverage.

From ground truth (training logs with the simulator's, or a motion-capture, truth):

- ``depth_rel`` = the ``quantile`` of ``max_i |z_model,i / z_true,i - 1|`` over the steps
  and over the lags a certificate holds (or moves) the trigger's depths
  (:func:`replay.stack.calibrate.lagged_depths`), times ``1 + margin``;
- ``twist_error`` = ``(w0, w1, w2)``: the envelope LP of
  :func:`replay.stack.calibrate.fit_envelope` on ``||V_achieved - V_model||`` against
  ``||V_model||`` (the shortfall grows with the command; a push or velocity noise does
  not, and ``w0`` takes it), times ``1 + margin``; none without achieved twists;
- the remainder: at each step the larger of ``||r_k|| - D_k - S_k`` (the other two parts
  at the true state, the largest over the lags) and the *pure* remainder, the residual
  with the true depths and the achieved twist (what is left when both are exact), fitted
  by the envelope LP of :func:`replay.stack.calibrate.fit_envelope` (``xi0 + k1 ||V|| +
  k2 ||V||^2``), times ``1 + margin``. The pure remainder keeps the remainder a bound of
  its own part where the other two over-cover.

The view table (:func:`fit_view_table`): ``||s_tracked - s_true||`` binned by the tracked
features' distance to the bounds (7) and their apparent size, the ``quantile`` of each bin
with at least ``min_count`` frames, times ``1 + margin`` (a bin with fewer: -1, which the
model answers with its largest figure; no table when no bin has enough).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from replay.config.ximodel import XiModel
from replay.stack.calibrate import (
    finite_quantile,
    fit_envelope,
    lagged_depths,
    one_step_residuals,
)
from replay.stack.residual import actuation_term, depth_term, view_figures
from replay.types import F64

#: default lower bin edges at 640 px wide (scaled with the width): distance to (7), size
BORDER_EDGES_640 = (0.0, 40.0, 80.0, 160.0)
SIZE_EDGES_640 = (0.0, 45.0, 70.0)
MIN_COUNT = 30  # frames a view bin needs for its own figure


@dataclass(frozen=True)
class Truth:
    """Training arrays, steps of several logs joined by NaN rows: the true features (steps,
    2n) [px], the model's twists and the achieved ones (steps, 6) (achieved: None when
    unknown), the model depths and the true ones (steps, n) [m]."""

    features: F64
    commands: F64
    achieved: F64 | None
    z: F64
    z_true: F64


def depth_ratio_errors(z: F64, z_true: F64) -> F64:
    """``max_i |z_i / z_true,i - 1|`` per row (NaN where a row is not finite)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out: F64 = np.max(np.abs(z / z_true - 1.0), axis=1)
    return out


def twist_errors(commands: F64, achieved: F64) -> F64:
    """``||V_achieved - V||`` per row [m/s, rad/s] (NaN where unknown)."""
    out: F64 = np.linalg.norm(achieved - commands, axis=1)
    return out


def _lags(tr: Truth, lam: float, dt: float, lags: int,
          moving: bool) -> list[tuple[F64, F64]]:
    """``(z_j, r_j)`` for the lag 0 and each lag of :func:`lagged_depths`: the model depths
    (NaN where the window is invalid) and the one-step residuals with them."""
    out = [(tr.z, one_step_residuals(tr.features, tr.commands, tr.z, lam, dt, moving))]
    for _, zj, bad in lagged_depths(tr.features, tr.commands, tr.z, lam, dt, lags, moving):
        r = one_step_residuals(tr.features, tr.commands, np.nan_to_num(zj, nan=1.0), lam,
                               dt, moving)
        r[bad[: r.shape[0]]] = np.nan
        out.append((zj, r))
    return out


def _part_terms(tr: Truth, zj: F64, depth_rel: float, model: XiModel, lam: float,
                dt: float) -> F64:
    """``D_k + S_k`` [px] at the true states with the model depths ``zj`` (NaN rows: NaN)."""
    out = np.full(tr.features.shape[0] - 1, math.nan)
    for k in range(out.size):
        s, v, z = tr.features[k], tr.commands[k], zj[k]
        if np.all(np.isfinite(s)) and np.all(np.isfinite(v)) and np.all(np.isfinite(z)):
            out[k] = (depth_term(s, v, z, lam, dt, depth_rel) + actuation_term(
                s, z, lam, dt, model.twist_error_bound(float(np.linalg.norm(v)))))
    return out


def pure_remainder(tr: Truth, lam: float, dt: float, fine: bool) -> F64:
    """``||s_{k+1} - f(s_k, V_achieved,k; z_true,k)||`` [px] (the model inputs where the
    achieved twist is unknown): the residual left when the depths and the twist are exact."""
    v = tr.commands if tr.achieved is None else np.where(np.isfinite(tr.achieved),
                                                         tr.achieved, tr.commands)
    out: F64 = np.linalg.norm(one_step_residuals(tr.features, v, tr.z_true, lam, dt, fine),
                              axis=1)
    return out


def fit_parts(tr: Truth, base: XiModel, lam: float, dt: float, lags: int = 1,
              moving: bool = False) -> XiModel:
    """``base`` (its ``eps_trk``, ``quantile``, ``margin``, ...) with the residual model from
    its parts fitted on ``tr`` (module docstring)."""
    f = 1.0 + base.margin
    per_lag = _lags(tr, lam, dt, lags, moving)
    ratios = np.concatenate([depth_ratio_errors(zj, tr.z_true) for zj, _ in per_lag])
    depth_rel = finite_quantile(ratios, base.quantile) * f
    twist: tuple[float, ...] = ()
    vn_all = np.linalg.norm(tr.commands, axis=1)
    if tr.achieved is not None:
        w = fit_envelope(vn_all, twist_errors(tr.commands, tr.achieved), base.quantile)
        twist = tuple(x * f for x in w)
    act = base.model_copy(update={"twist_error": twist})
    rest = pure_remainder(tr, lam, dt, moving)
    for zj, r in per_lag:
        left = np.linalg.norm(r, axis=1) - _part_terms(tr, zj, depth_rel, act, lam, dt)
        rest = np.fmax(rest, np.maximum(left, 0.0))
    v = np.linalg.norm(tr.commands[: rest.size], axis=1)
    xi0, k1, k2 = fit_envelope(v, rest, base.quantile)
    return base.model_copy(update={"residual": "parts", "depth_rel": depth_rel,
                                   "twist_error": twist, "xi0": xi0 * f, "k1": k1 * f,
                                   "k2": k2 * f})


def default_edges(width: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The view bins' lower edges [px] (border, size) for images ``width`` px wide."""
    f = width / 640.0
    return (tuple(x * f for x in BORDER_EDGES_640), tuple(x * f for x in SIZE_EDGES_640))


def fit_view_table(tracked: F64, truth: F64, bounds: tuple[tuple[float, ...], tuple[float, ...]],
                   base: XiModel, min_count: int = MIN_COUNT) -> XiModel:
    """``base`` with ``eps_trk`` by view fitted on the frames (module docstring), on the
    default bins of :func:`default_edges`."""
    be, se = default_edges(base.width)
    ok = np.all(np.isfinite(tracked), axis=1) & np.all(np.isfinite(truth), axis=1)
    noise = np.linalg.norm(tracked[ok] - truth[ok], axis=1)
    figs = np.array([view_figures(s, *bounds) for s in tracked[ok]]).reshape(-1, 2)
    bi = np.clip(np.searchsorted(be, figs[:, 0], side="right") - 1, 0, len(be) - 1)
    si = np.clip(np.searchsorted(se, figs[:, 1], side="right") - 1, 0, len(se) - 1)
    table = []
    for i, j in itertools.product(range(len(be)), range(len(se))):
        sel = (bi == i) & (si == j)
        table.append(finite_quantile(noise[sel], base.quantile) * (1.0 + base.margin)
                     if int(sel.sum()) >= min_count else -1.0)
    if all(x < 0.0 for x in table):  # no bin had enough frames: no table
        return base
    return base.model_copy(update={"view_border": be, "view_size": se,
                                   "eps_view": tuple(table)})


@dataclass(frozen=True)
class PartsCoverage:
    """Each part's coverage on one log: the share of steps inside its own bound (NaN where
    the part cannot be checked), and the total's."""

    depth_inside: float  # |z_model / z_true - 1| <= depth_rel (every point)
    actuation_inside: float  # ||V_achieved - V|| <= w0 + w1 ||V|| + w2 ||V||^2
    remainder_inside: float  # the pure remainder <= xi0 + k1 ||V|| + k2 ||V||^2
    checked: int  # one-step residuals whose pure remainder is known


def parts_coverage(model: XiModel, tr: Truth, lam: float, dt: float,
                   fine: bool) -> PartsCoverage:
    """:class:`PartsCoverage` of ``model`` on one log's arrays (its certificate depths in
    ``tr.z``; ``fine``: the realised rollout's step)."""
    dr = depth_ratio_errors(tr.z, tr.z_true)
    dr = dr[np.isfinite(dr)]
    depth_in = float(np.mean(dr <= model.depth_rel)) if dr.size else math.nan
    act_in = math.nan
    if tr.achieved is not None:
        te = twist_errors(tr.commands, tr.achieved)
        ok = np.isfinite(te) & np.all(np.isfinite(tr.commands), axis=1)
        bound = np.array([model.twist_error_bound(float(np.linalg.norm(v)))
                          for v in tr.commands[ok]])
        act_in = float(np.mean(te[ok] <= bound)) if ok.any() else math.nan
    pure = pure_remainder(tr, lam, dt, fine)
    rem = np.array([model.xi_bar(float(np.linalg.norm(v))) for v in tr.commands[: pure.size]])
    ok = np.isfinite(pure)
    inside = float(np.mean(pure[ok] <= rem[ok])) if ok.any() else math.nan
    return PartsCoverage(depth_in, act_in, inside, int(ok.sum()))
