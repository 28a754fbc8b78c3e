"""The camera model in the stack: :class:`CameraTracker` runs any tracker on a real
camera's frames and hands the controller ideal (undistorted) features, and
:func:`for_camera` maps a scenario to a camera by a stated rule (see
:mod:`replay.config.camera`)."""

from __future__ import annotations

import time

import numpy as np

from replay.config.camera import CameraModel
from replay.config.scenario import Scenario, rescale
from replay.stack.tracking.base import Tracker
from replay.types import F64, Observation, TrackResult


def real_features(camera: CameraModel, s: F64, lam: float) -> F64:
    """Ideal features (2n,) of focal ``lam`` [px] -> where ``camera`` sees them (2n,) [px,
    centred on the real image's centre ((W-1)/2, (H-1)/2), like every tracker's output]."""
    c = np.array([(camera.width - 1) / 2.0, (camera.height - 1) / 2.0])
    return np.asarray((camera.project(np.asarray(s, dtype=float).reshape(-1, 2) / lam) - c)
                      .reshape(-1), dtype=np.float64)


class CameraTracker(Tracker):
    """Runs ``inner`` (built for the real image) and returns ideal features of focal ``lam``
    [px]: the prediction goes to the real image through :meth:`CameraModel.project`, the
    tracked pixels come back through :meth:`CameraModel.normalise`. The call's time
    includes the conversion."""

    def __init__(self, inner: Tracker, camera: CameraModel, lam: float) -> None:
        self.inner, self.camera, self.lam = inner, camera, float(lam)
        self.name = inner.name
        self._c = np.array([(camera.width - 1) / 2.0, (camera.height - 1) / 2.0])

    def to_real(self, s: F64) -> F64:
        """Ideal features (2n,) -> the inner tracker's frame (2n,) (real image, centred)."""
        return real_features(self.camera, s, self.lam)

    def to_ideal(self, f: F64) -> F64:
        """The inner tracker's features (2n,) -> ideal features (2n,); NaN stays NaN."""
        px = np.asarray(f, dtype=float).reshape(-1, 2) + self._c
        out = np.full(px.shape, np.nan)
        ok = np.isfinite(px).all(axis=1)
        out[ok] = self.lam * self.camera.normalise(px[ok])
        return out.reshape(-1)

    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        t0, c0 = time.perf_counter(), time.process_time()
        pred = None if predicted is None else self.to_real(predicted)
        res = self.inner.track(obs, pred)
        px = np.asarray(res.features, dtype=float).reshape(-1, 2) + self._c
        valid = np.asarray(res.valid, dtype=bool) & self.camera.inside(px)
        feats = self.to_ideal(np.where(valid[:, None], px - self._c, np.nan).reshape(-1))
        status, reason = res.status, res.reason
        if valid.sum() < np.asarray(res.valid).sum():
            status = "partial" if valid.any() else "lost"
            reason = reason or "a point outside the image bounds (7)"
        return TrackResult(feats, tuple(bool(v) for v in valid), status,
                           (time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3,
                           reason)


def for_camera(sc: Scenario, cam: CameraModel) -> tuple[Scenario, str]:
    """The scenario mapped to ``cam`` and the rule, stated
    (see :func:`replay.config.scenario.rescale`):
    the controller works in the ideal (undistorted) pinhole image of focal ``cam.focal``
    with its origin at the principal point; every pixel quantity is scaled by
    ``f = cam.focal / camera.focal_px``, the bounds (7) are the camera's image."""
    lam = sc.camera.focal_px
    if cam.is_pinhole(lam) and (cam.width, cam.height) == (sc.camera.width, sc.camera.height):
        return sc, f"camera {cam.describe()}: the scenario's camera, used as is"
    f = cam.focal / lam
    ub, vb = cam.ideal_bounds()
    out = rescale(sc, f, cam.width, cam.height, ub, vb)
    rule = (f"camera {cam.describe()}: features are undistorted to the ideal pinhole image of "
            f"focal {cam.focal:.6g} px (origin at the principal point); the scenario's pixel "
            f"quantities (s*, s(0), xi_bar, eps0, feature noise) are scaled by f = "
            f"{cam.focal:.6g} / {lam:.6g} = {f:.4g} and q, p by 1/f^2, so (9a), (9d) and (19) "
            f"are unchanged; bounds (7): u in [{ub[0]:.1f}, {ub[1]:.1f}], v in "
            f"[{vb[0]:.1f}, {vb[1]:.1f}] px, checked on the real image")
    return out, rule
