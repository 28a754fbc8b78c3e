"""The rules behind every parameter the paper does not publish (ours, written down before
any trigger count was measured). ``derive_weights`` computes them; the scenario files hold
the numbers it gives, and a test checks that they agree.

- ``lam`` (focal length) = 600 px: a 640x480 USB camera with a 56 degree horizontal FOV.
- ``Q = q I``, ``q = 1`` [1/px^2].
- ``R``: each input is weighted like the pixel motion it causes in one step at the goal:
  ``r_trans = (lam dt / z*)^2``, ``r_rot = (lam dt)^2`` (z* the mean desired depth).
- ``P = p I``: the Riccati equation for ``A = I, B = dt L(s*)`` (8x6) has no stabilising
  solution (two modes are not controllable). We solve the DARE on the 6-dim controllable
  subspace ``range(B)`` (``A = I_6, B_r = U' B``, ``Q_r = q I_6``) and take ``p`` as the
  largest eigenvalue of that solution, so ``E`` bounds the infinite-horizon cost of the
  linearised model on that subspace.
- ``eps0``: Assumption 4 asks ``E = {s : h(s) in V_set}``. With ``h(e) = -K e`` the LQ gain
  of that DARE, ``eps0 = min_j Vbar_j / ||K_j||``: the largest ball on which ``h`` is
  admissible.
- ``alpha_Ef = alpha_eps / 2`` (the middle of the interval (0, alpha_eps)).
- ``xi_bar = feature_sigma sqrt(chi2_{2n, 0.99})``: the 99th percentile of the norm of
  Gaussian tracker noise of ``feature_sigma`` [px] per coordinate (chi2_{8,0.99} = 20.09).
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

from replay.stack.model import interaction_matrix

CHI2_8_099 = 20.090235029663233


@dataclass(frozen=True)
class Weights:
    q: float
    r_trans: float
    r_rot: float
    p: float
    eps0: float
    alpha_ef: float
    xi_bar: float


def dare_identity(b: np.ndarray, q: np.ndarray, r: np.ndarray, iters: int = 10_000) -> np.ndarray:
    """Stabilising solution of the DARE for ``A = I`` by fixed-point iteration."""
    p = q.copy()
    for _ in range(iters):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p)
        p_new = q + p - p @ b @ k
        p_new = (p_new + p_new.T) / 2
        if np.max(np.abs(p_new - p)) < 1e-12 * max(1.0, float(np.max(np.abs(p)))):
            return p_new
        p = p_new
    return p


def derive_weights(
    s_star: ArrayLike,
    z_star: ArrayLike,
    lam: float,
    dt: float,
    v_max: ArrayLike,
    feature_sigma: float,
    q: float = 1.0,
) -> Weights:
    """Apply the rules of this module's docstring."""
    zs = np.asarray(z_star, dtype=float)
    r_trans = (lam * dt / float(np.mean(zs))) ** 2
    r_rot = (lam * dt) ** 2
    b = dt * interaction_matrix(s_star, zs, lam)
    u, _, _ = np.linalg.svd(b, full_matrices=False)  # (8, 6) basis of range(B)
    b_r = u.T @ b
    rr = np.diag([r_trans] * 3 + [r_rot] * 3)
    p_r = dare_identity(b_r, q * np.eye(6), rr)
    p = float(np.max(np.linalg.eigvalsh(p_r)))
    k = np.linalg.solve(rr + b_r.T @ p_r @ b_r, b_r.T @ p_r) @ u.T  # (6, 8)
    vm = np.asarray(v_max, dtype=float).reshape(6)
    eps0 = float(np.min(vm / np.linalg.norm(k, axis=1)))
    a_eps = p * eps0**2
    xi_bar = feature_sigma * float(np.sqrt(CHI2_8_099))
    return Weights(q, r_trans, r_rot, p, eps0, a_eps / 2, xi_bar)
