"""How close the arm can bring the camera to the goal: the smallest image error to s*
over every joint configuration within the limits, by bounded least squares on the
features (their Jacobian: the interaction matrix (2) times the camera Jacobian) from home
and from random starts around it.

A controller cannot end closer to s* than this; a scenario whose figure is above its
final-error goal asks for a pose outside the arm's reach.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

from replay.config.scenario import Scenario
from replay.stack.model import interaction_matrix
from replay.types import F64, JsonDict
from sim_recorder.world import SimPlant

START_SPREAD = 0.4  # [m, rad] standard deviation of the random starts around home
TOL = 1e-12  # least squares' tolerances (on the cost, the step and the gradient)


@dataclass(frozen=True)
class Reach:
    """The best configuration found: ``error_px`` is ``||s(q) - s*||`` [px] there,
    ``rms_px`` the same as the run summary's final error (RMS over the 2n coordinates)."""

    error_px: float
    rms_px: float
    home_error_px: float  # ||s(home) - s*|| [px]
    joints: tuple[float, ...]  # [m, rad]
    starts: int

    def line(self) -> str:
        return (f"closest reachable to s*: {self.error_px:.3f} px ({self.rms_px:.3f} px RMS) "
                f"over {self.starts} starts; home {self.home_error_px:.1f} px")

    def to_dict(self) -> JsonDict:
        d: JsonDict = {k: v for k, v in asdict(self).items() if k != "joints"}
        d["joints"] = list(self.joints)
        return d


def closest_reachable(plant: SimPlant, sc: Scenario, starts: int = 30, seed: int = 0) -> Reach:
    """The smallest ``||s(q) - s*||`` over the joint limits (module docstring) for the
    scenario's s* and camera, from home and ``starts - 1`` random starts; the plant's joints
    are restored after."""
    if starts < 1:
        raise ValueError(f"starts must be >= 1, got {starts}")
    lo, hi = plant.joint_bounds
    target = np.asarray(sc.target.desired_features, dtype=float)
    lam = sc.camera.focal_px
    q_home = plant.home_joints

    def residual(q: F64) -> F64:
        plant.set_joints(q)
        return np.asarray(plant.features_now()[0] - target, dtype=float)

    def jacobian(q: F64) -> F64:
        plant.set_joints(q)
        s, z = plant.features_now()
        return np.asarray(interaction_matrix(s, z, lam) @ plant.camera_jacobian())

    rng = np.random.default_rng(seed)
    inner_lo, inner_hi = np.nextafter(lo, hi), np.nextafter(hi, lo)
    tries = [q_home] + [np.clip(q_home + rng.normal(0.0, START_SPREAD, q_home.size),
                                inner_lo, inner_hi) for _ in range(starts - 1)]
    try:
        home = float(np.linalg.norm(residual(q_home)))
        best = (home, q_home)
        for q0 in tries:
            fit = least_squares(residual, q0, jac=jacobian, bounds=(lo, hi), xtol=TOL,
                                ftol=TOL, gtol=TOL)
            err = float(np.linalg.norm(residual(fit.x)))
            if err < best[0]:
                best = (err, fit.x)
    finally:
        plant.set_joints(q_home)
    return Reach(error_px=best[0], rms_px=best[0] / np.sqrt(target.size), home_error_px=home,
                 joints=tuple(float(x) for x in best[1]), starts=len(tries))
