"""The visual tracking algorithms (VTA): dots, ORB + homography, ArUco/AprilTag markers, and
the ideal tracker."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from replay.errors import ConfigError
from replay.stack.tracking.aruco import DEFAULT_DICTIONARY, ArucoTracker
from replay.stack.tracking.base import Tracker
from replay.stack.tracking.blobs import BlobTracker
from replay.stack.tracking.ideal import IdealTracker
from replay.stack.tracking.orb import OrbTracker
from replay.types import F64

__all__ = ["ArucoTracker", "BlobTracker", "IdealTracker", "OrbTracker", "Tracker", "make_tracker"]


def make_tracker(name: str, width: int, height: int, u_bounds: Sequence[float],
                 v_bounds: Sequence[float], reference_image: np.ndarray | None = None,
                 reference_features: F64 | None = None, dictionary: str = "",
                 ids: tuple[int, ...] = ()) -> Tracker:
    """The tracker called ``name`` ("blobs", "orb", "aruco", "apriltag" or "ideal"); bounds
    [px, paper frame].

    "orb" needs the reference (desired-pose) image and its features; a missing one, or an
    unknown name, is a :class:`ConfigError`. "aruco"/"apriltag" take the marker
    ``dictionary`` (default DICT_4X4_50 / DICT_APRILTAG_36h11) and ``ids``.
    """
    if name in DEFAULT_DICTIONARY:
        return ArucoTracker(width, height, dictionary or DEFAULT_DICTIONARY[name], ids, name)
    if name == "blobs":
        return BlobTracker(width, height)
    if name == "ideal":
        return IdealTracker((u_bounds[0], u_bounds[1]), (v_bounds[0], v_bounds[1]))
    if name == "orb":
        if reference_image is None or reference_features is None:
            raise ConfigError("tracker 'orb' needs a reference image and reference features "
                              "(the desired-pose frame and s*)")
        return OrbTracker(reference_image, reference_features, width, height)
    raise ConfigError(f"unknown tracker {name!r} (allowed: blobs, orb, aruco, apriltag, ideal)")
