"""The rules behind every parameter the paper does not publish (ours, written down before
any trigger count was measured). ``derive_weights`` computes them; the scenario files hold
the numbers it gives, and a test checks that they agree.

- ``lam`` (focal length) = 600 px: a 640x480 USB camera with a 56 degree horizontal FOV.
- ``Q = q I``, ``q = 1`` [1/px^2].
- ``R``: each input is weighted like the pixel motion it causes in one step at the goal,
  ``r_trans = r_scale (lam dt / z*)^2``, ``r_rot = r_scale (lam dt)^2`` (z* the mean desired
  depth), and ``r_scale`` is the largest for which every mode of the LQ loop at s* (the DARE
  below, on the controllable subspace) is at least as fast as the classic IBVS law
  ``V = -lambda L^+ e`` with ``lambda = 1`` [1/s]: spectral radius of ``A - B K`` at most
  ``1 - lambda dt`` (0.9 at dt = 0.1 s; :func:`rule_r_scale`, a bisection on log r_scale:
  the radius grows with R). The two modes outside ``range(B)`` are not controllable by any
  R and are not counted. The three ``*-low-r.toml`` keep ``r_scale = 0.01``, a what-if on
  the weights (README, "What the weights do").
- ``P = p I``: the Riccati equation for ``A = I, B = dt L(s*)`` (8x6) has no stabilising
  solution (two modes are not controllable). We solve the DARE
  (``scipy.linalg.solve_discrete_are``, checked to be stabilising) on the 6-dim controllable
  subspace ``range(B)`` (``A = I_6, B_r = U' B``, ``Q_r = q I_6``) and take ``p`` as the
  largest eigenvalue of that solution, so ``E`` bounds the infinite-horizon cost of the
  linearised model on that subspace.
- ``eps0``: Assumption 4 asks ``E = {s : h(s) in V_set}``. With ``h(e) = -K e`` the LQ gain
  of that DARE, ``eps0 = min_j Vbar_j / ||K_j||``: the largest ball on which ``h`` is
  admissible.
- ``alpha_Ef = alpha_eps / 2`` (the middle of the interval (0, alpha_eps)).
- ``xi_bar = feature_sigma sqrt(chi2_{2n, 0.99})``: the 99th percentile of the norm of
  Gaussian tracker noise of ``feature_sigma`` [px] per coordinate, for the 2n coordinates
  of n points (``scipy.stats.chi2``; chi2_{8,0.99} = 20.09 for the paper's 4 points).
- ``sigma = 0.5`` (the middle of (0, 1)), ``B = 1`` (the solver converges to the optimum).
- ``terminal_penalty = 1``: the weight of the L1 slack of the soft (9d) (``replay.stack.mpc``):
  outside E_f a violation costs as much again as E, so far from the goal the OCP behaves
  like the plain MPC with a doubled terminal weight. We first set 100 (meant as an exact
  penalty); measured on the kinematic plant it drove every input to saturation, let
  features leave the image in the paper, rotation and disturbance scenarios and made the
  SQP fail on up to 27 solves per run, so we changed it to 1 before reporting any trigger
  count. It is not an exact penalty: each solve logs whether (9d) was active and met.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg, stats

from replay.errors import ConfigError
from replay.stack.model import interaction_matrix
from replay.types import F64

#: the probability of the noise quantile behind xi_bar
XI_QUANTILE = 0.99
#: the classic IBVS law's gain the weight rule compares the LQ loop with [1/s]
IBVS_GAIN = 1.0


def chi2_quantile(prob: float, dof: int) -> float:
    """The ``prob`` quantile of the chi-square distribution with ``dof`` degrees of
    freedom (``scipy.stats.chi2``); ``chi2_quantile(0.99, 8) = 20.0902...``."""
    return float(stats.chi2.ppf(prob, dof))


@dataclass(frozen=True)
class Weights:
    q: float
    r_trans: float
    r_rot: float
    p: float
    eps0: float
    alpha_ef: float
    xi_bar: float


def solve_dare(a: F64, b: F64, q: F64, r: F64) -> F64:
    """The stabilising solution ``P`` of the discrete algebraic Riccati equation
    ``P = A'PA - A'PB (R + B'PB)^-1 B'PA + Q`` (``scipy.linalg.solve_discrete_are``),
    checked: ``A - BK`` with ``K = (R + B'PB)^-1 B'PA`` has spectral radius < 1. No
    stabilising solution is a :class:`ConfigError` (the weight rule does not apply)."""
    try:
        p: F64 = np.asarray(linalg.solve_discrete_are(a, b, q, r), dtype=np.float64)
    except (np.linalg.LinAlgError, ValueError) as err:
        raise ConfigError(f"terminal weight: the DARE has no stabilising solution: {err}") \
            from err
    p = (p + p.T) / 2
    k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    rho = float(np.max(np.abs(np.linalg.eigvals(a - b @ k))))
    if not rho < 1.0:
        raise ConfigError(f"terminal weight: the DARE solution is not stabilising "
                          f"(spectral radius {rho:.6g})")
    return p


def _controllable(s_star: F64, zs: F64, lam: float, dt: float) -> tuple[F64, F64]:
    """``(U, B_r)``: an orthonormal basis ``U`` (8, 6) of ``range(B)``, ``B = dt L(s*)``, and
    ``B_r = U' B`` (6, 6), the input matrix on that subspace."""
    b = dt * interaction_matrix(s_star, zs, lam)
    u, _, _ = np.linalg.svd(b, full_matrices=False)
    return u, u.T @ b


def _r_diag(zs: F64, lam: float, dt: float, r_scale: float) -> F64:
    r_trans = r_scale * (lam * dt / float(np.mean(zs))) ** 2
    r_rot = r_scale * (lam * dt) ** 2
    return np.diag([r_trans] * 3 + [r_rot] * 3)


def lq_radius(s_star: ArrayLike, z_star: ArrayLike, lam: float, dt: float, r_scale: float,
              q: float = 1.0) -> float:
    """The spectral radius of the LQ loop ``A - B_r K`` at s* on the controllable subspace
    (``A = I``, the DARE of this module's docstring) for the weights of ``r_scale``."""
    zs = np.asarray(z_star, dtype=float)
    _, b_r = _controllable(np.asarray(s_star, dtype=float), zs, lam, dt)
    rr = _r_diag(zs, lam, dt, r_scale)
    p_r = solve_dare(np.eye(6), b_r, q * np.eye(6), rr)
    k = np.linalg.solve(rr + b_r.T @ p_r @ b_r, b_r.T @ p_r)
    return float(np.max(np.abs(np.linalg.eigvals(np.eye(6) - b_r @ k))))


def rule_r_scale(s_star: ArrayLike, z_star: ArrayLike, lam: float, dt: float,
                 q: float = 1.0) -> float:
    """The rule's ``r_scale``: the largest with ``lq_radius <= 1 - IBVS_GAIN dt`` (module
    docstring), by bisection on ``log10 r_scale`` in [-8, 4] to a relative 1e-12."""
    target = 1.0 - IBVS_GAIN * dt
    if not 0.0 < target < 1.0:
        raise ConfigError(f"weight rule: 1 - lambda dt = {target:g} must be in (0, 1)")
    lo, hi = -8.0, 4.0
    if lq_radius(s_star, z_star, lam, dt, 10.0**lo, q) > target:
        raise ConfigError("weight rule: no R makes the LQ loop fast enough")
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if lq_radius(s_star, z_star, lam, dt, 10.0**mid, q) <= target:
            lo = mid
        else:
            hi = mid
    return float(10.0**lo)


def derive_weights(
    s_star: ArrayLike,
    z_star: ArrayLike,
    lam: float,
    dt: float,
    v_max: ArrayLike,
    feature_sigma: float,
    q: float = 1.0,
    r_scale: float | None = None,
) -> Weights:
    """Apply the rules of this module's docstring (``r_scale`` None: :func:`rule_r_scale`)."""
    zs = np.asarray(z_star, dtype=float)
    if r_scale is None:
        r_scale = rule_r_scale(s_star, zs, lam, dt, q)
    u, b_r = _controllable(np.asarray(s_star, dtype=float), zs, lam, dt)
    rr = _r_diag(zs, lam, dt, r_scale)
    p_r = solve_dare(np.eye(6), b_r, q * np.eye(6), rr)
    p = float(np.max(np.linalg.eigvalsh(p_r)))
    k = np.linalg.solve(rr + b_r.T @ p_r @ b_r, b_r.T @ p_r) @ u.T  # (6, 8)
    vm = np.asarray(v_max, dtype=float).reshape(6)
    eps0 = float(np.min(vm / np.linalg.norm(k, axis=1)))
    a_eps = p * eps0**2
    xi_bar = feature_sigma * float(np.sqrt(chi2_quantile(XI_QUANTILE, zs.size * 2)))
    return Weights(q, float(rr[0, 0]), float(rr[3, 3]), p, eps0, a_eps / 2, xi_bar)
