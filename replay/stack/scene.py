"""The target and the camera poses of a scenario (PAPER-NOTES, "The experiment").

The paper's poses and features do not fit one pinhole model. The scene is built so the
features match instead:

- the target plane is the plane of the desired pose ``p*`` (target frame origin at
  ``p*[:3]`` in the camera frame, normal along the target's z axis);
- the four target points are ``s*`` back-projected onto that plane, so at the desired pose
  the camera sees exactly ``s*`` (residual 0 px up to rounding);
- the initial camera pose is where PnP on ``s(0)`` (OpenCV, planar IPPE then iterative
  refinement) puts it; :attr:`Scene.initial_residual_px` records how well it fits.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from replay.config.scenario import Scenario
from replay.errors import ConfigError
from replay.se3 import F64, inv, pose_matrix
from replay.stack.model import project


@dataclass(frozen=True)
class Scene:
    """Target geometry and the two camera poses, all derived from the scenario."""

    points_t: F64  # (4, 3) target points in the target frame [m]
    t_ct_desired: F64  # target pose in the camera frame at the goal
    t_ct_initial: F64  # target pose in the camera frame at the start (PnP on s(0))
    z_star: F64  # (4,) depth of each point at the goal [m]
    desired_residual_px: float  # RMS between projected and scenario s* [px]
    initial_residual_px: float  # RMS between projected and scenario s(0) [px]

    def features(self, t_ct: F64, lam: float) -> F64:
        """Features [px] of the target seen from a target-in-camera pose."""
        pc = (t_ct[:3, :3] @ self.points_t.T).T + t_ct[:3, 3]
        return project(pc, lam)

    def points_c(self, t_ct: F64) -> F64:
        return (t_ct[:3, :3] @ self.points_t.T).T + t_ct[:3, 3]


def camera_matrix(lam: float, cx: float, cy: float) -> F64:
    return np.array([[lam, 0.0, cx], [0.0, lam, cy], [0.0, 0.0, 1.0]])


def build_scene(sc: Scenario) -> Scene:
    """Back-project s* onto the plane of p* and solve the initial pose by PnP on s(0)."""
    return _build(sc.camera.focal_px, sc.target.desired_features, sc.target.initial_features,
                  sc.target.desired_pose, sc.camera.width, sc.camera.height)


@lru_cache(maxsize=32)
def _build(
    lam: float,
    s_star: tuple[float, ...],
    s0: tuple[float, ...],
    p_star: tuple[float, ...],
    width: int,
    height: int,
) -> Scene:
    t_des = pose_matrix(p_star)
    n = t_des[:3, 2]
    t = t_des[:3, 3]
    ss = np.asarray(s_star).reshape(4, 2)
    rays = np.column_stack([ss / lam, np.ones(4)])
    denom = rays @ n
    if np.any(np.abs(denom) < 1e-9):
        raise ConfigError(
            "target.desired_pose: a desired feature's ray is parallel to the target plane"
        )
    alpha = (n @ t) / denom
    if np.any(alpha <= 0):
        raise ConfigError("target.desired_pose: the target plane is behind the camera")
    pc = rays * alpha[:, None]
    points_t = (inv(t_des) @ np.column_stack([pc, np.ones(4)]).T).T[:, :3]
    z_star = pc[:, 2].copy()
    des_res = float(np.sqrt(np.mean((project(pc, lam) - np.asarray(s_star)) ** 2)))

    t_init = pnp_pose(points_t, np.asarray(s0, dtype=float), lam,
                      ((width - 1) / 2.0, (height - 1) / 2.0))
    if t_init is None:
        raise ConfigError("target.initial_features: PnP found no initial pose")
    scene = Scene(points_t, t_des, t_init, z_star, des_res, 0.0)
    init_res = float(np.sqrt(np.mean((scene.features(t_init, lam) - np.asarray(s0)) ** 2)))
    return Scene(points_t, t_des, t_init, z_star, des_res, init_res)


def pnp_pose(points_t: F64, s: F64, lam: float,
             centre: tuple[float, float] = (0.0, 0.0)) -> F64 | None:
    """The target-in-camera pose (4x4) whose projection fits the features ``s`` [px, centred
    coordinates] best: OpenCV's planar IPPE, then Levenberg-Marquardt refinement, in pixel
    coordinates shifted by ``centre`` [px]; None when PnP fails (a non-finite feature, or no
    solution)."""
    img = np.asarray(s, dtype=float).reshape(-1, 2) + np.asarray(centre)
    if not np.all(np.isfinite(img)):
        return None
    k = camera_matrix(lam, *centre)
    try:
        ok, rvec, tvec = cv2.solvePnP(points_t, img, k, None, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            return None
        rvec, tvec = cv2.solvePnPRefineLM(points_t, img, k, None, rvec, tvec)
    except cv2.error:
        return None
    rot, _ = cv2.Rodrigues(rvec)
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = np.asarray(tvec).reshape(3)
    return t


def estimate_depths(scene: Scene, s: F64, lam: float) -> F64 | None:
    """``mpc.depth = "estimated"``: the depth of each target point [m] by PnP on the target's
    known geometry from the tracked features ``s`` [px]; None when PnP fails or puts a point
    behind the camera."""
    t = pnp_pose(scene.points_t, s, lam)
    if t is None:
        return None
    z = scene.points_c(t)[:, 2]
    return z.copy() if np.all(np.isfinite(z)) and np.all(z > 0.0) else None
