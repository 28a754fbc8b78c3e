"""The feature tracker: ORB keypoints matched to the reference (desired) image.

The reference image's ORB keypoints and descriptors are computed once. Per call: ORB on
the current frame, brute-force Hamming matching with cross-check, a RANSAC homography
(``cv2.findHomography``, 3 px), then a least-squares refit on the RANSAC inliers. The 4
reference points (paper frame -> OpenCV pixels -> H -> paper frame) are the tracked
features. The prediction is not used (the homography is global).

Lost when: fewer than ``MIN_MATCHES`` matches or ``MIN_INLIERS`` inliers, or a
degenerate H (not finite, the mapped points behind the projective line, or a local scale
outside [1/20, 20]). A point mapped outside the image is invalid.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from replay.errors import ConfigError
from replay.stack.tracking.base import Tracker, TrackerOptions
from replay.stack.tracking.blobs import finish, gray_of
from replay.types import F64, Observation, TrackResult

MIN_MATCHES = 12
MIN_INLIERS = 10
RANSAC_PX = 3.0  # reprojection threshold [px]


class OrbTracker(Tracker):
    """ORB + homography tracker; ``reference_features`` (2n,) [px, paper frame]."""

    name = "orb"

    def __init__(self, reference_image: np.ndarray, reference_features: F64, width: int,
                 height: int, n_features: int = 500) -> None:
        self.width, self.height = int(width), int(height)
        self.cx, self.cy = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        ref = gray_of(reference_image, self.width, self.height)
        if ref is None:
            raise ConfigError(f"orb tracker: the reference image is not a {width}x{height} uint8 "
                              "mono or BGR frame")
        feats = np.asarray(reference_features, dtype=np.float64).reshape(-1)
        if feats.size % 2 or feats.size == 0 or not np.isfinite(feats).all():
            raise ConfigError("orb tracker: reference_features must be 2n finite numbers [px]")
        self.ref_px = feats.reshape(-1, 2) + np.array([self.cx, self.cy])
        self.orb = cv2.ORB.create(nfeatures=int(n_features))
        self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
        kp, des = self.orb.detectAndCompute(ref, None)
        if des is None or len(kp) < MIN_MATCHES:
            raise ConfigError(f"orb tracker: the reference image has {len(kp)} ORB keypoints, "
                              f"fewer than {MIN_MATCHES} (no texture?)")
        self.ref_kp = np.array([k.pt for k in kp], dtype=np.float32)
        self.ref_des = des

    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """Track the reference points in ``obs.image``; ``predicted`` is ignored."""
        t0, c0 = time.perf_counter(), time.process_time()
        n = len(self.ref_px)
        nan = np.full(2 * n, np.nan)
        gray = gray_of(obs.image, self.width, self.height)
        if gray is None:
            return finish(nan, [False] * n, t0, c0, status="bad_image")
        h = self._homography(gray)
        if h is None:
            return finish(nan, [False] * n, t0, c0, status="lost")
        q = np.c_[self.ref_px, np.ones(n)] @ h.T
        if not np.isfinite(q).all() or (q[:, 2] <= 1e-9).any():
            return finish(nan, [False] * n, t0, c0, status="lost")
        px = q[:, :2] / q[:, 2:3]
        inside = (px[:, 0] >= 0) & (px[:, 0] <= self.width - 1)
        inside &= (px[:, 1] >= 0) & (px[:, 1] <= self.height - 1)
        feats = (px - np.array([self.cx, self.cy])).reshape(-1)
        return finish(feats, [bool(v) for v in inside], t0, c0)

    def _homography(self, gray: np.ndarray) -> F64 | None:
        """Reference -> current pixel homography (3, 3), or None if too weak/degenerate."""
        kp, des = self.orb.detectAndCompute(gray, None)
        if des is None or len(kp) < MIN_MATCHES:
            return None
        matches = self.matcher.match(self.ref_des, des)
        if len(matches) < MIN_MATCHES:
            return None
        src = self.ref_kp[[m.queryIdx for m in matches]]
        dst = np.array([kp[m.trainIdx].pt for m in matches], dtype=np.float32)
        h, mask = cv2.findHomography(src, dst, cv2.RANSAC, RANSAC_PX)
        if h is None or mask is None or int(mask.sum()) < MIN_INLIERS:
            return None
        inl = mask.reshape(-1).astype(bool)
        h2, _ = cv2.findHomography(src[inl], dst[inl], 0)
        if h2 is not None and np.isfinite(h2).all():
            h = h2
        return _checked(np.asarray(h, dtype=np.float64))


def _checked(h: F64) -> F64 | None:
    """``h`` normalised to h[2, 2] = 1, or None if not finite or degenerate."""
    if not np.isfinite(h).all() or abs(h[2, 2]) < 1e-12:
        return None
    hn: F64 = np.asarray(h / h[2, 2], dtype=np.float64)
    det = float(np.linalg.det(hn[:2, :2]))
    if not 1.0 / 400.0 <= det <= 400.0:  # local area scale outside [1/20, 20]^2
        return None
    return hn


def build(options: TrackerOptions) -> OrbTracker:
    """The ``orb`` tracker; it needs the reference image and its features."""
    if options.reference_image is None or options.reference_features is None:
        raise ConfigError("tracker 'orb' needs a reference image and reference features "
                          "(the desired-pose frame and s*)")
    return OrbTracker(options.reference_image, options.reference_features, options.width,
                      options.height)
