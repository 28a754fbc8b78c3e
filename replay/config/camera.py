"""The camera of a log: intrinsics and lens distortion, and the map to the ideal pinhole
image the controller works in (:class:`replay.stack.camera.CameraTracker` applies it).

A real camera has a matrix K (fx, fy, cx, cy) and a distortion model (``plumb_bob``,
``rational_polynomial``, ``equidistant`` as in ROS ``CameraInfo``, or ``none``). The
controller's model (1)-(5) needs the features of an ideal pinhole of focal ``lam`` with
its origin on the optical axis: ``s = lam (x/z, y/z)``. :class:`CameraModel` maps a
tracker's pixels to those (undistort to normalised coordinates with
``cv2.undistortPoints`` / ``cv2.fisheye.undistortPoints``, times ``lam``) and back
(``cv2.projectPoints`` / ``cv2.fisheye.projectPoints``); :class:`CameraTracker` runs any
tracker in the real image and hands the controller ideal features, with the image bounds
(7) checked in the real image (a point outside it is invalid).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from replay.errors import ConfigError
from replay.types import F64

MODELS = ("plumb_bob", "rational_polynomial", "equidistant", "none")
_N_COEFFS = {"plumb_bob": (4, 5), "rational_polynomial": (8, 14), "equidistant": (4, 4),
             "none": (0, 0)}
_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class CameraModel:
    """A camera: size [px], K (row-major 3x3) [px], distortion model and coefficients,
    and ``source`` (where it came from, for messages)."""

    width: int
    height: int
    k: tuple[float, ...]
    model: str = "none"
    dist: tuple[float, ...] = ()
    source: str = "scenario"

    @property
    def fx(self) -> float:
        return self.k[0]

    @property
    def fy(self) -> float:
        return self.k[4]

    @property
    def principal(self) -> tuple[float, float]:
        """(cx, cy) [px], OpenCV pixel coordinates."""
        return (self.k[2], self.k[5])

    @property
    def focal(self) -> float:
        """The mean focal length (fx + fy) / 2 [px]."""
        return (self.fx + self.fy) / 2.0

    def describe(self) -> str:
        d = "no distortion" if self.model == "none" else \
            f"{self.model} [{', '.join(f'{c:.4g}' for c in self.dist)}]"
        return (f"{self.width}x{self.height} px, fx {self.fx:.6g} fy {self.fy:.6g} px, "
                f"c ({self.k[2]:.6g}, {self.k[5]:.6g}) px, {d} ({self.source})")

    def is_pinhole(self, lam: float) -> bool:
        """True when this camera *is* the ideal image of focal ``lam`` [px] with the origin at
        the image centre (then the conversion is the identity and is skipped)."""
        centre = ((self.width - 1) / 2.0, (self.height - 1) / 2.0)
        no_dist = self.model == "none" or not any(self.dist)
        return no_dist and self.fx == lam and self.fy == lam and self.principal == centre \
            and self.k[1] == 0.0

    def _kd(self) -> tuple[F64, F64]:
        return np.asarray(self.k, dtype=float).reshape(3, 3), np.asarray(self.dist, dtype=float)

    def normalise(self, px: F64) -> F64:
        """Pixels (n, 2) of the real image -> undistorted normalised coordinates (n, 2)."""
        p = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        k, d = self._kd()
        if self.model == "equidistant":
            out = cv2.fisheye.undistortPoints(p, k, d, criteria=_CRITERIA)
        else:
            out = cv2.undistortPoints(p, k, d if d.size else None, criteria=_CRITERIA)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def project(self, xn: F64) -> F64:
        """Normalised coordinates (n, 2) -> pixels (n, 2) of the real image."""
        x = np.asarray(xn, dtype=np.float64).reshape(-1, 2)
        if x.shape[0] == 0:
            return np.zeros((0, 2))
        pts = np.column_stack([x, np.ones(len(x))]).reshape(-1, 1, 3)
        k, d = self._kd()
        zero = np.zeros(3)
        if self.model == "equidistant":
            out, _ = cv2.fisheye.projectPoints(pts, zero, zero, k, d)
        else:
            out, _ = cv2.projectPoints(pts, zero, zero, k, d if d.size else None)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def inside(self, px: F64) -> np.ndarray:
        """Which pixels (n, 2) lie in the image [0, W-1] x [0, H-1] (bounds (7))."""
        p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        return np.isfinite(p).all(axis=1) & (p[:, 0] >= 0) & (p[:, 0] <= self.width - 1) \
            & (p[:, 1] >= 0) & (p[:, 1] <= self.height - 1)

    def ideal_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The image rectangle in the ideal frame of focal ``focal`` [px]: u and v bounds
        (7) of the OCP (the distorted border is approximated by its principal-point
        rectangle; the real bounds are checked by :class:`CameraTracker`)."""
        cx, cy = self.principal
        su, sv = self.focal / self.fx, self.focal / self.fy
        return ((-cx * su, (self.width - 1 - cx) * su), (-cy * sv, (self.height - 1 - cy) * sv))


def camera_model(width: int, height: int, k: Sequence[float], model: str,
                 dist: Sequence[float], source: str) -> CameraModel:
    """A validated :class:`CameraModel`; a fault is a :class:`ConfigError` naming ``source``."""
    kk = tuple(float(x) for x in k)
    dd = tuple(float(x) for x in dist)
    model = model or ("plumb_bob" if dd else "none")
    if model not in MODELS:
        raise ConfigError(f"{source}: distortion model {model!r} is not supported "
                          f"({', '.join(MODELS)}); give an [intrinsics] table in the topic map")
    if len(kk) != 9 or not all(math.isfinite(x) for x in kk) or kk[0] <= 0 or kk[4] <= 0:
        raise ConfigError(f"{source}: camera matrix K = {list(kk)} is not calibrated (fx, fy "
                          "must be > 0); give an [intrinsics] table in the topic map")
    lo, hi = _N_COEFFS[model]
    if model == "none":
        dd = ()
    elif model == "plumb_bob" and len(dd) == 8:
        model = "rational_polynomial"  # some drivers label 8 coefficients plumb_bob
    elif not lo <= len(dd) <= hi and not (model == "equidistant" and len(dd) > 4
                                          and not any(dd[4:])):
        raise ConfigError(f"{source}: {model} needs {lo}-{hi} distortion coefficients, got "
                          f"{len(dd)}")
    if model == "equidistant":
        dd = dd[:4]
    if width < 16 or height < 16:
        raise ConfigError(f"{source}: camera size {width}x{height} px is too small")
    return CameraModel(int(width), int(height), kk, model, dd, source)


def pinhole(width: int, height: int, focal_px: float, source: str = "scenario") -> CameraModel:
    """The ideal camera of a scenario: focal ``focal_px``, the origin at the image centre."""
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    return CameraModel(width, height, (focal_px, 0.0, cx, 0.0, focal_px, cy, 0.0, 0.0, 1.0),
                       "none", (), source)
