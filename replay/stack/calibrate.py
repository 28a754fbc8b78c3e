"""Calibrate the disturbance model (:class:`replay.config.ximodel.XiModel`) from residuals, and
measure its coverage on held-out data.

- **From ground truth** (:func:`fit_from_truth`): ``eps_trk`` = the ``quantile`` of
  ``||s_tracked(k) - s_true(k)||``; ``xi_bar(V)`` from the true one-step deviations
  ``||s_true(k+1) - f(s_true(k), V_k)||`` (:func:`fit_envelope`); both times
  ``1 + margin``.
- **From tracked features only** (:func:`fit_from_growth`, a real robot's log): at rest
  (every input of the window below ``v_rest``) the j-step open-loop error
  ``e_j = s(k+j) - s_hat(k+j|k)`` is tracker noise at both ends (constant in j) plus the
  accumulated disturbance (growing with j). A line ``q_j = c + b j`` through the
  ``quantile`` of ``||e_j||``, j = 1..j_max (least squares, c, b >= 0) separates them:
  ``eps_trk = c / sqrt(2)`` (two independent noisy ends), ``xi0 >= b``; the moving part of
  ``xi_bar(V)`` is fitted to ``max(||r_k|| - c, 0)``. This is an estimate, not a bound:
  the coverage on held-out logs is what validates it.
- **The envelope** (:func:`fit_envelope`): residual norms binned by ``||V||`` (log-spaced
  edges), the ``quantile`` of each bin placed at the bin's smallest ``||V||`` (so the
  monotone model covers the whole bin); then the
  coefficients ``xi0, k1, k2 >= 0`` minimising ``sum_b model(v_b) / q_b`` subject to
  ``model(v_b) >= q_b`` for every bin (a 3-variable linear programme, solved exactly by
  enumerating its vertices), with ``xi0`` at least the slowest bin's quantile (the data
  say nothing below the slowest input, so the model does not extrapolate to 0 there).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from replay.config.ximodel import Envelope, XiModel
from replay.stack.model import depth_rate, nominal_step, predict, realised_step
from replay.stack.residual import view_figures
from replay.types import F64

Mask = NDArray[np.bool_]  # a row mask
EDGES = (0.0, 1e-4, 3e-4, 1e-3, 3e-3, 0.01, 0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.5, 2.0)


def one_step_residuals(feats: F64, commands: F64, z: F64, lam: float, dt: float,
                       fine: bool = False) -> F64:
    """``r_k = s_{k+1} - f(s_k, V_k)`` (5), ``(steps-1, 2n)`` [px], NaN where a frame is
    lost; ``z`` (steps, n) the model depths [m]; ``fine``: ``f`` is
    :func:`replay.stack.model.realised_step` (the realised rollout's step) instead of (5)."""
    n = max(feats.shape[0] - 1, 0)
    out = np.full((n, feats.shape[1]), np.nan)
    for k in range(n):
        if np.all(np.isfinite(feats[k])) and np.all(np.isfinite(feats[k + 1])):
            nxt = (realised_step(feats[k], z[k], commands[k], lam, dt)[0] if fine
                   else nominal_step(feats[k], commands[k], z[k], lam, dt))
            out[k] = feats[k + 1] - nxt
    return out


def lagged_depths(feats: F64, commands: F64, z: F64, lam: float, dt: float, lags: int,
                  moving: bool = False) -> Iterator[tuple[int, F64, Mask]]:
    """For j = 1..lags-1: ``(j, z_j, bad)``, ``z_j[k]`` the model depths of step ``k - j``
    held to step k (``moving``: moved to k along ``feats`` and ``commands`` by
    :func:`replay.stack.model.depth_rate`, as the certificate's realised rollout moves
    them) [m], ``bad[k]`` where that window crosses a NaN row of ``z`` (a gap between logs)
    or starts before the first row (``z_j`` is NaN there)."""
    # gap[k + 1] - gap[k - j]: how many NaN rows of z lie in rows k - j .. k
    gap = np.concatenate([[0], np.cumsum(~np.all(np.isfinite(z), axis=1))])
    for j in range(1, lags):
        zj = np.full_like(z, np.nan)
        zj[j:] = z[:-j]
        bad = np.zeros(z.shape[0], dtype=bool)
        bad[j:] = gap[j + 1:] != gap[:-j - 1]
        bad[:j] = True
        zj[bad] = np.nan
        if moving:  # step i of the lag: rows k - j + i of feats and commands move z to k
            for i in range(j):
                rows = np.arange(z.shape[0]) - j + i
                ok = rows >= 0
                zj[ok] += dt * depth_rate(feats[rows[ok]], zj[ok], commands[rows[ok]], lam)
        yield j, zj, bad


def held_residual_norms(feats: F64, commands: F64, z: F64, lam: float, dt: float,
                        lags: int = 1, moving: bool = False) -> F64:
    """``max_{j < lags} ||s_{k+1} - f(s_k, V_k; z_{k-j})||`` [px]: the one-step residual with
    the model depths held from up to ``lags - 1`` steps back (a certificate holds the
    trigger's depths over its interval, so the residual it needs includes their drift);
    ``moving``: the depths moved to step k (:func:`lagged_depths`) instead of held, and the
    step is the rollout's (:func:`replay.stack.model.realised_step`). A lag whose window
    crosses a NaN row of ``z`` (a gap between logs) is skipped."""
    best = np.linalg.norm(one_step_residuals(feats, commands, z, lam, dt, moving), axis=1)
    for j, zj, bad in lagged_depths(feats, commands, z, lam, dt, lags, moving):
        rj = np.linalg.norm(one_step_residuals(feats, commands, np.nan_to_num(zj, nan=1.0),
                                               lam, dt, moving), axis=1)
        rj[bad[: rj.size] | (np.arange(rj.size) < j)] = np.nan
        best = np.fmax(best, rj)
    out: F64 = best
    return out


def _bins(v: F64, r: F64, quantile: float) -> tuple[F64, F64]:
    """(v_b, q_b): per ||V|| bin, its smallest ||V|| and the quantile of its residuals."""
    vb, qb = [], []
    edges = [*EDGES[:-1], max(EDGES[-1], float(np.max(v)) + 1.0)] if v.size else list(EDGES)
    for lo, hi in itertools.pairwise(edges):
        sel = (v >= lo) & (v < hi)
        if sel.any():
            vb.append(float(np.min(v[sel])))
            qb.append(float(np.quantile(r[sel], quantile, method="higher")))
    return np.asarray(vb), np.asarray(qb)


def fit_envelope(v_norms: F64, res_norms: F64, quantile: float,
                 xi0_min: float = 0.0) -> tuple[float, float, float]:
    """``(xi0, k1, k2) >= 0`` of the envelope LP (module docstring), ``xi0 >= xi0_min``."""
    ok = np.isfinite(v_norms) & np.isfinite(res_norms)
    vb, qb = _bins(np.asarray(v_norms)[ok], np.asarray(res_norms)[ok], quantile)
    if vb.size == 0:
        return xi0_min, 0.0, 0.0
    xi0_min = max(xi0_min, float(qb[0]))  # no extrapolation below the slowest data
    basis = np.stack([np.ones_like(vb), vb, vb * vb], axis=1)
    w = basis.T @ (1.0 / np.maximum(qb, 1e-12))
    # constraints a x >= c: the bins, x >= 0 and xi0 >= xi0_min
    a = np.vstack([basis, np.eye(3)])
    c = np.concatenate([qb, [xi0_min, 0.0, 0.0]])
    best, best_x = math.inf, np.array([max(float(qb.max()), xi0_min), 0.0, 0.0])
    for rows in itertools.combinations(range(a.shape[0]), 3):
        sub = a[list(rows)]
        if abs(np.linalg.det(sub)) < 1e-12:
            continue
        x = np.linalg.solve(sub, c[list(rows)])
        if np.all(a @ x >= c - 1e-9 * np.maximum(1.0, np.abs(c))) and w @ x < best:
            best, best_x = float(w @ x), x
    x0, x1, x2 = (float(v) if v > 0.0 else 0.0 for v in best_x)  # no -0.0
    return max(x0, xi0_min), x1, x2


def finite_quantile(x: F64, quantile: float) -> float:
    """The ``quantile`` of the finite entries of ``x`` (the next higher sample; 0 without
    any)."""
    x = x[np.isfinite(x)]
    return float(np.quantile(x, quantile, method="higher")) if x.size else 0.0


def fit_from_truth(tracked: F64, truth: F64, commands: F64, z: F64, lam: float, dt: float,
                   width: int, quantile: float = 0.999, margin: float = 0.2,
                   goal: tuple[F64, float] | None = None, lags: int = 1,
                   moving: bool = False) -> XiModel:
    """The model from ground truth (module docstring); arrays stacked over training logs
    must not join steps of different logs (pass NaN rows between them). ``goal`` =
    (s*, goal radius [px]) also fits ``eps_trk_goal`` on the frames within the radius;
    ``lags``: the residuals hold the depths up to ``lags - 1`` steps (``moving``: move
    them, :func:`held_residual_norms`)."""
    noise = np.linalg.norm(tracked - truth, axis=1)
    eps = finite_quantile(noise, quantile)
    eps_goal, radius = -1.0, 0.0
    if goal is not None:
        s_star, radius = goal
        near = np.linalg.norm(tracked - s_star, axis=1) <= radius
        eps_goal = finite_quantile(noise[near], quantile) * (1.0 + margin) if near.any() else -1.0
    res = held_residual_norms(truth, commands, z, lam, dt, lags, moving)
    v = np.linalg.norm(commands[: res.size], axis=1)
    xi0, k1, k2 = fit_envelope(v, res, quantile)
    f = 1.0 + margin
    return XiModel(eps_trk=eps * f, xi0=xi0 * f, k1=k1 * f, k2=k2 * f, width=width,
                   quantile=quantile, margin=margin, source="truth", eps_trk_goal=eps_goal,
                   goal_radius=radius)


def growth_quantiles(feats: F64, commands: F64, z: F64, lam: float, dt: float, quantile: float,
                     j_max: int = 10, v_rest: float = 1e-3) -> F64:
    """The ``quantile`` of ``||e_j||`` at rest for j = 1..j_max [px] (NaN: no window)."""
    still = np.linalg.norm(commands, axis=1) < v_rest
    errs: list[list[float]] = [[] for _ in range(j_max)]
    for k in range(feats.shape[0] - 1):
        if not np.all(np.isfinite(feats[k])):
            continue
        jj = min(j_max, feats.shape[0] - 1 - k)
        if jj < 1 or not still[k:k + jj].all():
            continue
        pred = predict(feats[k], commands[k:k + jj], z[k], lam, dt)
        for j in range(1, jj + 1):
            e = float(np.linalg.norm(feats[k + j] - pred[j]))
            if math.isfinite(e):
                errs[j - 1].append(e)
    return np.array([float(np.quantile(e, quantile, method="higher")) if e else np.nan
                     for e in errs])


def fit_from_growth(feats: F64, commands: F64, z: F64, lam: float, dt: float, width: int,
                    quantile: float = 0.999, margin: float = 0.2, j_max: int = 10,
                    v_rest: float = 1e-3) -> XiModel:
    """The model from tracked features alone (module docstring)."""
    q = growth_quantiles(feats, commands, z, lam, dt, quantile, j_max, v_rest)
    js = np.arange(1, q.size + 1, dtype=float)
    ok = np.isfinite(q)
    c, b = _line_nonneg(js[ok], q[ok])
    res = np.linalg.norm(one_step_residuals(feats, commands, z, lam, dt), axis=1)
    v = np.linalg.norm(commands[: res.size], axis=1)
    xi0, k1, k2 = fit_envelope(v, np.maximum(res - c, 0.0), quantile, xi0_min=b)
    f = 1.0 + margin
    return XiModel(eps_trk=c / math.sqrt(2.0) * f, xi0=xi0 * f, k1=k1 * f, k2=k2 * f,
                   width=width, quantile=quantile, margin=margin, source="growth")


def _line_nonneg(x: F64, y: F64) -> tuple[float, float]:
    """Least squares ``y = c + b x`` with ``c, b >= 0``."""
    if x.size == 0:
        return 0.0, 0.0
    if x.size >= 2:
        b, c = np.polyfit(x, y, 1)
        if b >= 0 and c >= 0:
            return float(c), float(b)
    c_only = max(float(np.mean(y)), 0.0)
    b_only = max(float(x @ y / (x @ x)), 0.0)
    e_c = float(np.sum((y - c_only) ** 2))
    e_b = float(np.sum((y - b_only * x) ** 2))
    return (c_only, 0.0) if e_c <= e_b else (0.0, b_only)


@dataclass(frozen=True)
class Coverage:
    """How well a model covers residuals: the share inside, the worst excess [px], and the
    share inside per coordinate (``|r_c| <= xi_bar(V)``)."""

    checked: int
    inside: float
    worst_excess_px: float
    worst_step: int
    per_coordinate: tuple[float, ...]


def coverage(bounds: F64, residuals: F64) -> Coverage:
    """Coverage of ``||r_k|| <= bounds[k]`` [px] over the rows of ``residuals`` where both
    are finite (``bounds``: the model's ``xi_bar`` at each step,
    :func:`replay.stack.residual.xi_bounds`)."""
    b = np.asarray(bounds, dtype=float)[: residuals.shape[0]]
    ok = np.all(np.isfinite(residuals), axis=1) & np.isfinite(b)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return Coverage(0, math.nan, math.nan, -1, ())
    bound = b[idx]
    r = residuals[idx]
    excess = np.linalg.norm(r, axis=1) - bound
    per = tuple(float(np.mean(np.abs(r[:, c]) <= bound)) for c in range(r.shape[1]))
    w = int(np.argmax(excess))
    return Coverage(int(idx.size), float(np.mean(excess <= 0.0)), float(excess[w]),
                    int(idx[w]), per)


def realised_fraction(commands: F64, achieved: F64) -> F64:
    """``alpha_k = <achieved_k, V_k> / ||V_k||^2``: the share of each commanded twist the
    robot realised along it (NaN where ``V_k = 0`` or a twist is missing)."""
    n2 = np.einsum("ij,ij->i", commands, commands)
    dot = np.einsum("ij,ij->i", achieved, commands)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n2 > 1e-12, dot / n2, np.nan)


def fit_input_box(commands: F64, achieved: F64, v_max: F64, margin: float = 0.1,
                  realised: float = 0.98, min_command: float = 0.5) -> tuple[float, ...]:
    """The realisable input box ``v_real = c v_max`` [m/s, rad/s] from commanded vs achieved
    twists: a step whose realised fraction ``alpha_k`` (:func:`realised_fraction`) is below
    ``realised`` reached the edge of what the robot realises along ``V_k`` at
    ``alpha_k V_k``; a box ``c v_max`` that holds no such unrealised twist needs
    ``c <= ||alpha_k V_k / v_max||_inf`` (the robot's joint rates scale with the twist, so
    along ``V_k`` it realises exactly up to there). ``c`` is the smallest such bound over the
    steps, times ``1 - margin``; 1 (the box itself) when every step was realised. Only
    commands with ``||V_k / v_max||_inf >= min_command`` count: below it the shortfall is
    the arm's posture motion and the damping of its inverse kinematics, not a limit."""
    vm = np.asarray(v_max, dtype=float).reshape(6)
    alpha = realised_fraction(commands, achieved)
    big = np.max(np.abs(commands) / vm, axis=1) >= min_command
    short = np.isfinite(alpha) & (alpha < realised) & big
    if not short.any():
        return tuple(float(x) for x in vm)
    edge = np.max(np.abs(np.clip(alpha[short], 0.0, 1.0)[:, None] * commands[short]) / vm,
                  axis=1)
    c = min(1.0, float(np.min(edge))) * (1.0 - margin)
    return tuple(float(c * x) for x in vm)


def calibration_envelope(tracked: F64, commands: F64, z: F64, s_star: F64,
                         bounds: tuple[tuple[float, ...], tuple[float, ...]]) -> Envelope:
    """The ranges the training rows covered (:class:`~replay.config.ximodel.Envelope`):
    tracked error, ``||V||``, border distance, apparent size, model depths (NaN rows
    skipped)."""
    ok = np.all(np.isfinite(tracked), axis=1) & np.all(np.isfinite(z), axis=1)
    s = tracked[ok]
    figs = np.array([view_figures(x, *bounds) for x in s]) if s.size else np.zeros((1, 2))
    err = np.linalg.norm(s - s_star, axis=1) if s.size else np.zeros(1)
    vn = np.linalg.norm(commands[ok], axis=1) if s.size else np.zeros(1)
    zz = z[ok] if s.size else np.ones((1, 1))
    return Envelope(error_px=float(err.max()), v_norm=float(vn.max()),
                    border_px=float(figs[:, 0].min()),
                    size_px=(float(figs[:, 1].min()), float(figs[:, 1].max())),
                    depth_m=(float(zz.min()), float(zz.max())))
