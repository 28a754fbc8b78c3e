"""The IBVS model of the paper, Section II: projection (1), interaction matrix (2)-(3),
discrete nominal model (4)/(5).

Features are ``s = [u1 v1 ... un vn]`` in pixels with the image centre at the origin,
``u`` to the right and ``v`` down; the camera input is ``V = [Tx Ty Tz wx wy wz]`` in
the camera frame ([m/s], [rad/s]).

One formula (:func:`_point_rows`) builds the rows of the interaction matrix from
element-wise operations only, so the same code serves numpy arrays (simulation,
audits) and CasADi ``SX``/``MX`` column vectors (the OCP). Nothing else in the code
base writes the formula again.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar, overload

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
#: a CasADi symbol of the OCP: ``SX`` or ``MX`` (one kind per expression)
Sym = TypeVar("Sym", ca.SX, ca.MX)
#: what :func:`_point_rows` works on: numpy columns, or CasADi columns of one kind
Column = TypeVar("Column", FloatArray, ca.SX, ca.MX)
Rows = tuple[Sequence[Column], Sequence[Column]]


def project(points_c: ArrayLike, lam: float) -> FloatArray:
    """Projection (1): ``u = lam x / z``, ``v = lam y / z`` [px].

    ``points_c`` is an ``(n, 3)`` array of points in the camera frame [m]; returns the
    stacked features ``[u1 v1 ... un vn]`` [px].
    """
    p = np.asarray(points_c, dtype=float).reshape(-1, 3)
    uv: FloatArray = (lam * p[:, :2] / p[:, 2:3]).reshape(-1)
    return uv


@overload
def _point_rows(u: FloatArray, v: FloatArray, z: FloatArray, lam: float) -> Rows[FloatArray]: ...
@overload
def _point_rows(u: Sym, v: Sym, z: Sym | ca.DM, lam: float | Sym) -> Rows[Sym]: ...
def _point_rows(u: Column, v: Column, z: Column | ca.DM, lam: float | Column
                ) -> tuple[Sequence[Column | ca.DM], Sequence[Column | ca.DM]]:
    """The two rows of the point interaction matrix (2) as six column expressions each.

    Works element-wise on numpy arrays and on CasADi column vectors alike.
    """
    zero = 0.0 * u
    row_u = [-lam / z + zero, zero, u / z, u * v / lam, -(lam**2 + u * u) / lam, v]
    row_v = [zero, -lam / z + zero, v / z, (lam**2 + v * v) / lam, -u * v / lam, -u]
    return row_u, row_v


def interaction_matrix(s: ArrayLike, z: ArrayLike, lam: float) -> FloatArray:
    """Overall interaction matrix L(z, s) of (3), ``(2n, 6)``, numpy.

    ``s`` [px] are the stacked features, ``z`` [m] the depth of each point, ``lam``
    the focal length [px]. Each 2x6 block is the point matrix of (2).
    """
    sv = np.asarray(s, dtype=float).reshape(-1)
    zv = np.broadcast_to(np.asarray(z, dtype=float), (sv.size // 2,))
    row_u, row_v = _point_rows(sv[0::2], sv[1::2], zv, lam)
    out = np.empty((sv.size, 6))
    out[0::2] = np.stack(row_u, axis=1)
    out[1::2] = np.stack(row_v, axis=1)
    return out


def interaction_matrix_sym(s: Sym, z: Sym | ca.DM | FloatArray, lam: float | Sym) -> Sym:
    """Overall interaction matrix L(z, s) of (3) for CasADi symbols (``SX`` or ``MX``).

    ``s`` is a ``(2n, 1)`` symbol, ``z`` a ``(n, 1)`` symbol or numeric column, ``lam`` a
    number or a scalar symbol (a parameter of a generated function).
    """
    n2 = s.shape[0]
    u = s[0:n2:2]
    v = s[1:n2:2]
    zz = z if isinstance(z, ca.SX | ca.MX | ca.DM) else ca.DM(
        np.asarray(z, dtype=float).reshape(-1, 1))
    row_u, row_v = _point_rows(u, v, zz, lam)
    bu = ca.horzcat(*row_u)
    bv = ca.horzcat(*row_v)
    rows: list[Sym] = []
    for i in range(n2 // 2):
        rows.append(bu[i, :])
        rows.append(bv[i, :])
    return ca.vertcat(*rows)


def nominal_step(s: ArrayLike, v: ArrayLike, z: ArrayLike, lam: float, dt: float) -> FloatArray:
    """Discrete nominal model (4)/(5): ``s_{k+1} = s_k + dt L(z, s_k) V_k`` [px].

    For the *unknown*-depth case pass ``z = z*`` (the depths at the desired pose), for
    the *known* case the measured depths.
    """
    sv = np.asarray(s, dtype=float).reshape(-1)
    vv = np.asarray(v, dtype=float).reshape(6)
    nxt: FloatArray = sv + dt * interaction_matrix(sv, z, lam) @ vv
    return nxt


def nominal_step_sym(s: Sym, v: Sym, z: Sym | ca.DM | FloatArray, lam: float | Sym,
                     dt: float | Sym) -> Sym:
    """Discrete nominal model (4)/(5) for CasADi symbols."""
    return s + dt * ca.mtimes(interaction_matrix_sym(s, z, lam), v)


def predict(
    s0: ArrayLike, inputs: ArrayLike, z: ArrayLike, lam: float, dt: float
) -> FloatArray:
    """Roll the nominal model (5) over an input sequence: returns ``(len(inputs)+1, 2n)``."""
    s = np.asarray(s0, dtype=float).reshape(-1)
    seq = np.asarray(inputs, dtype=float).reshape(-1, 6)
    out = np.empty((seq.shape[0] + 1, s.size))
    out[0] = s
    for j, vj in enumerate(seq):
        s = nominal_step(s, vj, z, lam, dt)
        out[j + 1] = s
    return out


def depth_rate(s: ArrayLike, z: ArrayLike, v: ArrayLike, lam: float) -> FloatArray:
    """The rate of each point's depth [m/s] under the camera twist ``v`` [m/s, rad/s]: for
    the point ``P = (X, Y, Z)`` in the camera frame ``dP/dt = -T - w x P``, so
    ``dZ/dt = -Tz - wx Y + wy X`` with ``X = u Z / lam``, ``Y = v Z / lam`` (the features
    ``s`` [px], the depths ``z`` [m]); rows of ``s`` and ``z`` broadcast (steps, 2n), (steps, n)."""
    sv = np.asarray(s, dtype=float)
    zv = np.asarray(z, dtype=float)
    vv = np.asarray(v, dtype=float)
    u, w = sv[..., 0::2], sv[..., 1::2]
    tz, wx, wy = vv[..., 2:3], vv[..., 3:4], vv[..., 4:5]
    if vv.ndim == 1:
        tz, wx, wy = vv[2], vv[3], vv[4]
    out: FloatArray = -tz + zv * (wy * u - wx * w) / lam
    return out


def realised_step(s: ArrayLike, z: ArrayLike, v: ArrayLike, lam: float,
                  dt: float) -> tuple[FloatArray, FloatArray]:
    """One step of the continuous model (4) under a held twist ``v`` [m/s, rad/s] with
    the depths moving: the features by classic Runge-Kutta (RK4) on ``ds/dt = L(s, z(t))
    v``, the depths along the step linear in time, ``z(t) = z + t dz/dt`` with
    :func:`depth_rate` at the step's start (so that the step is a map of ``s`` for a
    schedule fixed at its start); returns ``(s_next, z_next)`` [px], [m]. Against the
    Euler step (5) it removes the discretisation error: on the paper run's realised
    twists, 0.35 px a step at ``||V|| = 0.2-0.3`` (640x480) with (5), 0.02 px with it."""
    sv = np.asarray(s, dtype=float).reshape(-1)
    zv = np.broadcast_to(np.asarray(z, dtype=float), (sv.size // 2,))
    vv = np.asarray(v, dtype=float).reshape(6)
    zd = depth_rate(sv, zv, vv, lam)

    def g(x: FloatArray, c: float) -> FloatArray:
        out: FloatArray = interaction_matrix(x, zv + (c * dt) * zd, lam) @ vv
        return out

    k1 = g(sv, 0.0)
    k2 = g(sv + (0.5 * dt) * k1, 0.5)
    k3 = g(sv + (0.5 * dt) * k2, 0.5)
    k4 = g(sv + dt * k3, 1.0)
    nxt: FloatArray = sv + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    z_next: FloatArray = zv + dt * zd
    return nxt, z_next


def predict_with_depths(s0: ArrayLike, z0: ArrayLike, inputs: ArrayLike, lam: float,
                        dt: float) -> tuple[FloatArray, FloatArray]:
    """:func:`realised_step` rolled over ``inputs`` (the depths moving, not held):
    ``(len(inputs)+1, 2n)`` states [px] and ``(len(inputs)+1, n)`` depths [m]."""
    s = np.asarray(s0, dtype=float).reshape(-1)
    z = np.broadcast_to(np.asarray(z0, dtype=float), (s.size // 2,)).copy()
    seq = np.asarray(inputs, dtype=float).reshape(-1, 6)
    states, depths = np.empty((seq.shape[0] + 1, s.size)), np.empty((seq.shape[0] + 1, z.size))
    states[0], depths[0] = s, z
    for j, vj in enumerate(seq):
        s, z = realised_step(s, z, vj, lam, dt)
        states[j + 1], depths[j + 1] = s, z
    return states, depths
