"""Constants and bounds of the stability analysis (Section IV of the paper).

All functions are pure. Where the paper leaves a quantity loose, the docstring says
which reading is used.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.typing import ArrayLike

SQRT2 = math.sqrt(2.0)


def lipschitz_cf_unknown(
    dt: float, v_max: ArrayLike, u_bar: float, v_bar: float, lam: float, z_star: float
) -> float:
    """C_f for the *unknown*-depth model, eq. (10, Lemma 1).

    ``v_max`` = [Tx Ty Tz wx wy wz] bounds; ``z_star`` [m] is the desired depth. With
    several points the code passes the smallest desired depth (the largest term).
    """
    t = np.asarray(v_max, dtype=float).reshape(6)
    m = max(u_bar, v_bar)
    terms = [
        dt * t[2] / z_star,
        2 * SQRT2 * t[3] * dt * m / lam,
        2 * dt * t[3] * v_bar / lam,
        dt * t[5],
        2 * dt * t[4] * u_bar / lam,
        2 * SQRT2 * t[4] * dt * m / lam,
        1.0,
    ]
    return float(5 * SQRT2 * max(terms))


def lipschitz_cf_known(
    dt: float, v_max: ArrayLike, u_bar: float, v_bar: float, lam: float, z_star: float
) -> float:
    """C_f for the *known*-depth model, eq. (11, Lemma 1).

    The paper prints ``max(u_bar v_bar)`` in two terms; it is read as ``max(u_bar, v_bar)``
    as in (10).
    """
    t = np.asarray(v_max, dtype=float).reshape(6)
    m = max(u_bar, v_bar)
    terms = [
        1.0,
        dt * t[2] * u_bar / z_star,
        2 * SQRT2 * t[3] * dt * m / lam,
        2 * dt * t[4] * u_bar / lam,
        2 * SQRT2 * t[4] * dt * m / lam,
        2 * dt * t[3] * v_bar / lam,
        dt * lam * t[0] / z_star,
        dt * lam * t[1] / z_star,
        dt * t[5],
    ]
    return float(5 * SQRT2 * max(terms))


def lipschitz_cF(n_points: int, u_bar: float, v_bar: float, q_diag: ArrayLike) -> float:
    """C_F, the Lipschitz constant of the stage cost F, eq. (14, Lemma 4).

    ``C_F = 2 sqrt(n (u_bar^2 + v_bar^2)) sigma_max(Q)``.
    """
    return 2.0 * math.sqrt(n_points * (u_bar**2 + v_bar**2)) * float(np.max(np.abs(q_diag)))


def lipschitz_cE(eps0: float, p_diag: ArrayLike) -> float:
    """C_E, the Lipschitz constant of E in the set E, Assumption 3: ``2 eps0 sigma_max(P)``."""
    return 2.0 * eps0 * float(np.max(np.abs(p_diag)))


def alpha_eps(eps0: float, p_diag: ArrayLike) -> float:
    """alpha_eps of Assumption 4: ``max(p_1..p_2n) eps0^2``."""
    return float(np.max(p_diag)) * eps0**2


@functools.lru_cache(maxsize=4096)
def geometric_sum(c: float, terms: int) -> float:
    """``sum_{i=0}^{terms-1} c^i`` (0 for ``terms <= 0``; kept: a trigger decision asks
    for every length up to the horizon)."""
    return float(sum(c**i for i in range(max(terms, 0))))


def lemma2_bound(j: int, cf: float, xi_bar: float) -> float:
    """Lemma 2, eq. (12): ``||s_{k+j} - s_hat(k+j|k)|| <= sum_{i=0}^{j-1} C_f^i xi_bar`` [px].

    ``j = 0`` gives 0 (the prediction starts at the measurement).
    """
    if j < 0:
        raise ValueError(f"j must be >= 0, got {j}")
    return geometric_sum(cf, j) * xi_bar


def theorem1_xi_bar(
    m: int, horizon: int, cf: float, c_e: float, a_eps: float, a_ef: float
) -> float:
    """Admissible disturbance bound of (17, Theorem 1) for ``m in [0, N-2]`` [px].

    ``xi_bar <= (alpha_eps - alpha_Ef) / (C_E C_f^{(N-1)-m} sum_{i=0}^{m} C_f^i)``.
    """
    if not 0 <= m <= horizon - 2:
        raise ValueError(f"m must be in [0, {horizon - 2}], got {m}")
    return (a_eps - a_ef) / (c_e * cf ** ((horizon - 1) - m) * geometric_sum(cf, m + 1))
