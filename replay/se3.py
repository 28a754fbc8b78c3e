"""Rigid motions: poses as 4x4 homogeneous matrices, twists as [T; w] (body frame).

A camera that moves with the constant body twist ``V`` for ``dt`` goes from ``T_wc`` to
``T_wc @ exp(dt V)``; the achieved twist between two poses is ``log(T_k^-1 T_k+1) / dt``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def hat(w: ArrayLike) -> F64:
    """Skew-symmetric matrix of a 3-vector."""
    x, y, z = np.asarray(w, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rpy_matrix(rx: float, ry: float, rz: float) -> F64:
    """Rotation ``Rz(rz) Ry(ry) Rx(rx)`` (roll about x first) [rad]."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    rot_x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    rot: F64 = rot_z @ rot_y @ rot_x
    return rot


def pose_matrix(p: ArrayLike) -> F64:
    """``[x y z rx ry rz]`` (metres, roll-pitch-yaw radians) to a 4x4 matrix."""
    x, y, z, rx, ry, rz = np.asarray(p, dtype=float).reshape(6)
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(rx, ry, rz)
    t[:3, 3] = (x, y, z)
    return t


def inv(t: ArrayLike) -> F64:
    """Inverse of a rigid transform."""
    m = np.asarray(t, dtype=float)
    out = np.eye(4)
    out[:3, :3] = m[:3, :3].T
    out[:3, 3] = -m[:3, :3].T @ m[:3, 3]
    return out


def so3_exp(w: ArrayLike) -> F64:
    """Rodrigues' formula."""
    wv = np.asarray(w, dtype=float).reshape(3)
    th = float(np.linalg.norm(wv))
    k = hat(wv)
    if th < 1e-12:
        small: F64 = np.eye(3) + k
        return small
    rot: F64 = np.eye(3) + np.sin(th) / th * k + (1 - np.cos(th)) / th**2 * (k @ k)
    return rot


def se3_exp(xi: ArrayLike) -> F64:
    """Exponential of a twist ``[v; w]`` (already multiplied by the time)."""
    x = np.asarray(xi, dtype=float).reshape(6)
    v, w = x[:3], x[3:]
    th = float(np.linalg.norm(w))
    k = hat(w)
    if th < 1e-9:
        jac = np.eye(3) + 0.5 * k
    else:
        jac = np.eye(3) + (1 - np.cos(th)) / th**2 * k + (th - np.sin(th)) / th**3 * (k @ k)
    out = np.eye(4)
    out[:3, :3] = so3_exp(w)
    out[:3, 3] = jac @ v
    return out


def se3_log(t: ArrayLike) -> F64:
    """Logarithm of a rigid transform: the twist ``[v; w]`` with ``se3_exp(xi) == t``."""
    m = np.asarray(t, dtype=float)
    r = m[:3, :3]
    c = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    th = float(np.arccos(c))
    if th < 1e-9:
        w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2
        vinv = np.eye(3) - 0.5 * hat(w)
    else:
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        w = th / (2 * np.sin(th)) * axis
        k = hat(w)
        c2 = (1 / th**2) * (1 - th * np.sin(th) / (2 * (1 - np.cos(th))))
        vinv = np.eye(3) - 0.5 * k + c2 * (k @ k)
    return np.concatenate([vinv @ m[:3, 3], w])


def achieved_twist(t_prev: ArrayLike, t_next: ArrayLike, dt: float) -> F64:
    """Body twist that moves pose ``t_prev`` to ``t_next`` in ``dt`` [m/s, rad/s]."""
    return se3_log(inv(t_prev) @ np.asarray(t_next, dtype=float)) / dt


def quat_from_matrix(r: ArrayLike) -> F64:
    """Unit quaternion ``[x y z w]`` of a rotation matrix (on Python floats: the same
    IEEE operations as on numpy scalars, a fifth of the time; the norm as numpy's)."""
    m = np.asarray(r, dtype=float)[:3, :3].tolist()
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s,
             0.25 * s]
    else:
        diag = (m[0][0], m[1][1], m[2][2])
        i = diag.index(max(diag))  # the first largest, as argmax
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i][i] - m[j][j] - m[k][k])
        q = [0.0, 0.0, 0.0, (m[k][j] - m[j][k]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j][i] + m[i][j]) / s
        q[k] = (m[k][i] + m[i][k]) / s
    qa = np.array(q, dtype=float)
    unit: F64 = qa / math.sqrt(float(qa.dot(qa)))  # np.linalg.norm of a 1-D real vector
    return unit


def matrix_from_quat(q: ArrayLike) -> F64:
    """Rotation matrix of a quaternion ``[x y z w]``."""
    x, y, z, w = np.asarray(q, dtype=float).reshape(4) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
