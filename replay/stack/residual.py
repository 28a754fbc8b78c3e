"""The disturbance model's bounds at a state: ``xi_bar(s, V)`` of the residual model and
``eps_trk`` of the tracker by view (:class:`replay.config.ximodel.XiModel`).

**The residual from its parts** (``residual = "parts"``). The true one-step deviation
``xi_k = s_{k+1} - f(s_k, V_k; z_k)`` of the model the certificate rolls out has three
sources, each bounded on its own:

- *the depths* (the model's ``z_i`` against the true ones): the translation moves point i
  by ``dt (1/z_i) A_i(s) T`` with ``A_i(s) = [[-lam, 0, u_i], [0, -lam, v_i]]`` (the first
  three columns of (2) times ``z_i``), so an error ``Delta(1/z_i)`` moves it by
  ``dt |Delta(1/z_i)| ||A_i(s) T||``; with ``|z_i / z_true,i - 1| <= depth_rel``,
  ``|Delta(1/z_i)| <= depth_rel / z_i``, and over the 2n coordinates
  ``D(s, V) = dt depth_rel sqrt(sum_i (||A_i(s) T|| / z_i)^2)`` [px]
  (:func:`depth_term`);
- *the actuation* (the twist the robot realised against the model's, the command or the
  plant's realised twist): with ``||V_true - V|| <= e(V) = w0 + w1 ||V|| + w2 ||V||^2``
  (``twist_error``), the error is at most ``S(s, V) = dt ||L(s, z)||_2 e(V)`` [px]
  (:func:`actuation_term`; a twist realised along itself at the fraction alpha has
  ``w1 = 1 - alpha``, and ``w0`` bounds what the robot does unasked: a push, velocity
  noise);
- *the remainder* (the step's own integration error, the second-order cross terms, the
  tracker-free rest): ``xi0 + k1 ||V|| + k2 ||V||^2`` [px], calibrated on what the other
  two leave.

``xi_bar(s, V) = D + S + remainder``. Lemma 2 needs the bound at the true state, which
lies within ``beta_j`` of the tube's centre ``s_hat_j``: :func:`xi_bound` takes the
supremum of each part over that ball (``||A_i(s) T|| <= ||A_i(s_hat) T|| + |Tz| beta``
exactly, and each entry of ``L_i`` by its largest magnitude over the disc). With
``residual = "norm"`` the bound is ``xi_bar(||V||)`` of one fit.

**The tracker by view.** The tracker's error depends on where the target is in the image
and how large it appears: ``eps_trk`` is tabulated over bins of the features' smallest
distance to the bounds (7) and of their apparent size (RMS distance to the centroid)
(:func:`tracker_bound`); near the goal ``eps_trk_goal`` applies, and a bin without
calibration data takes the largest figure of the table.
"""

from __future__ import annotations

import math

import numpy as np

from replay.config.ximodel import XiModel
from replay.stack.model import interaction_matrix
from replay.types import F64


def view_figures(s: F64, u_bounds: tuple[float, ...],
                 v_bounds: tuple[float, ...]) -> tuple[float, float]:
    """``(border, size)`` [px] of the features ``s`` (2n,): the smallest distance of a
    feature to the bounds (7) (negative outside), and the RMS distance of the points to
    their centroid (the target's apparent size)."""
    u, v = s[0::2], s[1::2]
    border = float(min(np.min(u - u_bounds[0]), np.min(u_bounds[1] - u),
                       np.min(v - v_bounds[0]), np.min(v_bounds[1] - v)))
    size = float(np.sqrt(np.mean((u - u.mean()) ** 2 + (v - v.mean()) ** 2)))
    return border, size


def tracker_bound(model: XiModel, s: F64, s_star: F64,
                  bounds: tuple[tuple[float, ...], tuple[float, ...]]) -> float:
    """``beta_0`` [px] for tracked features ``s``: ``eps_trk_goal`` within ``goal_radius``
    of ``s_star``, else the view table's bin of ``s`` (:func:`view_figures` against the
    bounds (7)), else ``eps_trk``."""
    err = float(np.linalg.norm(np.asarray(s, dtype=float) - s_star))
    if not model.eps_view or (model.eps_trk_goal >= 0.0 and err <= model.goal_radius):
        return model.tracker_bound(err)
    return model.view_bound(*view_figures(np.asarray(s, dtype=float), *bounds))


def depth_term(s: F64, v: F64, z: F64, lam: float, dt: float, depth_rel: float,
               radius: float = 0.0) -> float:
    """``D(s, V)`` [px] (module docstring), its supremum over ``||s' - s|| <= radius``
    [px]; ``s`` (2n,) [px], ``v`` (6,), ``z`` (n,) the model depths [m]."""
    if depth_rel <= 0.0:
        return 0.0
    u, w = s[0::2], s[1::2]
    tx, ty, tz = (float(x) for x in np.asarray(v, dtype=float).reshape(6)[:3])
    at = np.hypot(-lam * tx + u * tz, -lam * ty + w * tz) + abs(tz) * max(radius, 0.0)
    zz = np.broadcast_to(np.asarray(z, dtype=float), u.shape)
    return dt * depth_rel * float(np.sqrt(np.sum((at / zz) ** 2)))


def _l_norm_sup(s: F64, z: F64, lam: float, radius: float) -> float:
    """An upper bound of ``||L(s', z)||_F`` over ``||s' - s|| <= radius``: every entry of
    (2) by its largest magnitude with ``|u'| <= |u| + radius``, ``|v'| <= |v| + radius``."""
    if radius <= 0.0:
        return float(np.linalg.norm(interaction_matrix(s, z, lam)))
    u = np.abs(s[0::2]) + radius
    w = np.abs(s[1::2]) + radius
    zz = np.broadcast_to(np.asarray(z, dtype=float), u.shape)
    with np.errstate(over="ignore"):  # a tube grown without bound: an infinite bound
        sq = (2.0 * (lam / zz) ** 2 + (u * u + w * w) / zz**2 + 2.0 * (u * w / lam) ** 2
              + (lam + u * u / lam) ** 2 + (lam + w * w / lam) ** 2 + u * u + w * w)
        return float(np.sqrt(np.sum(sq)))


def actuation_term(s: F64, z: F64, lam: float, dt: float, twist_error: float,
                   radius: float = 0.0) -> float:
    """``S(s, V)`` [px] (module docstring) for a twist error bound ``twist_error`` =
    ``e(V)`` [m/s, rad/s], its supremum over ``||s' - s|| <= radius``."""
    if twist_error <= 0.0:
        return 0.0
    return dt * _l_norm_sup(s, z, lam, radius) * twist_error


def xi_bound(model: XiModel, s: F64, v: F64, z: F64, lam: float, dt: float,
             radius: float = 0.0) -> float:
    """``xi_bar(s, V)`` [px] over the ball ``||s' - s|| <= radius`` [px] (module
    docstring); ``xi_bar(||V||)`` for a model of one fit."""
    vv = np.asarray(v, dtype=float).reshape(6)
    vn = float(np.linalg.norm(vv))
    if model.residual != "parts":
        return model.xi_bar(vn)
    ss = np.asarray(s, dtype=float).reshape(-1)
    return (model.xi_bar(vn) + depth_term(ss, vv, z, lam, dt, model.depth_rel, radius)
            + actuation_term(ss, z, lam, dt, model.twist_error_bound(vn), radius))


def xi_bounds(model: XiModel, states: F64, inputs: F64, z: F64, lam: float,
              dt: float) -> F64:
    """:func:`xi_bound` at each row (k) of ``states`` (m, 2n) under ``inputs`` (m, 6) with
    the depths ``z`` (m, n) [m], at the point (radius 0); NaN where a row is not finite."""
    out = np.full(states.shape[0], math.nan)
    for k in range(states.shape[0]):
        if (np.all(np.isfinite(states[k])) and np.all(np.isfinite(inputs[k]))
                and np.all(np.isfinite(z[k]))):
            out[k] = xi_bound(model, states[k], inputs[k], z[k], lam, dt)
    return out


def tracker_bounds(model: XiModel, feats: F64, s_star: F64,
                   bounds: tuple[tuple[float, ...], tuple[float, ...]]) -> F64:
    """:func:`tracker_bound` at each row of ``feats`` (steps, 2n) [px]; NaN where a row is
    not finite."""
    out = np.full(feats.shape[0], math.nan)
    for k, s in enumerate(feats):
        if np.all(np.isfinite(s)):
            out[k] = tracker_bound(model, s, s_star, bounds)
    return out
