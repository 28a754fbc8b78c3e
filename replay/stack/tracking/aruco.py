"""The marker tracker: ArUco and AprilTag markers (``cv2.aruco``, OpenCV 5 API).

The four points are either the four corners of one marker (``ids = (i,)``), in the order
of s* (top-left, top-right, bottom-left, bottom-right of the marker as printed), or the
centres of four markers (``ids = (a, b, c, d)``, in s* order; a centre is the crossing of
the marker's diagonals, exact under perspective). With ``ids = ()`` the lowest id found
in the frame is taken. Corners are refined to sub-pixel accuracy
(``CORNER_REFINE_SUBPIX``). A marker that is not found is a lost point with its reason
("marker 7 (DICT_4X4_50) not found; found ids [2, 5]").
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from replay.errors import ConfigError
from replay.stack.tracking.base import Tracker, TrackerOptions
from replay.stack.tracking.blobs import finish, gray_of, image_fault
from replay.types import F64, Observation, TrackResult

N_POINTS = 4
#: ArUco corner order (TL, TR, BR, BL, clockwise) -> s* order (TL, TR, BL, BR)
CORNER_ORDER = (0, 1, 3, 2)
DEFAULT_DICTIONARY = {"aruco": "DICT_4X4_50", "apriltag": "DICT_APRILTAG_36h11"}
#: the dictionaries tried, in this order, when a goal frame is searched for a marker
COMMON_DICTIONARIES = {
    "aruco": ("DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "DICT_7X7_1000",
              "DICT_ARUCO_ORIGINAL"),
    "apriltag": ("DICT_APRILTAG_36h11", "DICT_APRILTAG_25h9", "DICT_APRILTAG_16h5",
                 "DICT_APRILTAG_36h10"),
}


def dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined ``cv2.aruco`` dictionary ``name``; unknown = :class:`ConfigError`."""
    code = getattr(cv2.aruco, name, None) if name.startswith("DICT_") else None
    if not isinstance(code, int):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ConfigError(f"marker dictionary {name!r} is not one of {', '.join(known)}")
    return cv2.aruco.getPredefinedDictionary(code)


def detector(name: str) -> cv2.aruco.ArucoDetector:
    """A detector for dictionary ``name`` with sub-pixel corner refinement."""
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 5
    params.cornerRefinementMaxIterations = 100
    params.cornerRefinementMinAccuracy = 0.001
    return cv2.aruco.ArucoDetector(dictionary(name), params)


def detect(det: cv2.aruco.ArucoDetector, gray: np.ndarray) -> dict[int, F64]:
    """Every marker found: id -> its corners (4, 2) [px, OpenCV], TL, TR, BR, BL."""
    corners, ids, _ = det.detectMarkers(gray)
    if ids is None:
        return {}
    return {int(i): np.asarray(c, dtype=np.float64).reshape(4, 2)
            for i, c in zip(np.asarray(ids).reshape(-1), corners, strict=True)}


def centre(c: F64) -> F64:
    """The crossing of the diagonals TL-BR and TR-BL of a marker's corners (4, 2) [px]."""
    p0, p1, p2, p3 = c
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return np.asarray(c.mean(axis=0), dtype=np.float64)
    t = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
    return np.asarray(p0 + t * d1, dtype=np.float64)


class ArucoTracker(Tracker):
    """The marker tracker of the module docstring, on frames of ``width`` x ``height`` [px];
    features in the paper frame (origin at the image centre) [px]."""

    def __init__(self, width: int, height: int, dictionary_name: str,
                 ids: tuple[int, ...] = (), family: str = "aruco") -> None:
        if len(ids) not in (0, 1, N_POINTS):
            raise ConfigError(f"marker ids {list(ids)}: give one id (its 4 corners) or four "
                              "(their centres)")
        self.name = family
        self.width, self.height = int(width), int(height)
        self.dictionary_name, self.ids = dictionary_name, tuple(int(i) for i in ids)
        self._det = detector(dictionary_name)
        self._c = np.array([(self.width - 1) / 2.0, (self.height - 1) / 2.0])

    def points(self, found: dict[int, F64]) -> tuple[F64, list[bool], str]:
        """The 4 points (4, 2) [px, OpenCV] from the markers found, their validity and the
        reason for the missing ones."""
        nan = np.full((N_POINTS, 2), np.nan)
        ids = self.ids or ((min(found),) if found else ())
        if len(ids) <= 1:
            if ids and ids[0] in found:
                return found[ids[0]][list(CORNER_ORDER)], [True] * N_POINTS, ""
            return nan, [False] * N_POINTS, self._missing(ids, found)
        pts, valid = nan.copy(), [i in found for i in ids]
        for j, i in enumerate(ids):
            if i in found:
                pts[j] = centre(found[i])
        return pts, valid, "" if all(valid) else self._missing(
            tuple(i for i in ids if i not in found), found)

    def _missing(self, ids: tuple[int, ...], found: dict[int, F64]) -> str:
        what = f"marker {', '.join(map(str, ids))}" if ids else "no marker"
        seen = f"found ids {sorted(found)}" if found else "none found"
        return f"{what} ({self.dictionary_name}) not found; {seen}"

    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """The 4 points in ``obs.image`` (the prediction is not needed: detection is global)."""
        t0, c0 = time.perf_counter(), time.process_time()
        nan = np.full(2 * N_POINTS, np.nan)
        gray = gray_of(obs.image, self.width, self.height)
        if gray is None:
            return finish(nan, [False] * N_POINTS, t0, c0, status="bad_image",
                          reason=image_fault(obs.image, self.width, self.height))
        pts, valid, reason = self.points(detect(self._det, gray))
        return finish((pts - self._c).reshape(-1), valid, t0, c0, reason=reason)


def build_aruco(options: TrackerOptions) -> ArucoTracker:
    """The ``aruco`` tracker (the options' dictionary, else DICT_4X4_50, and ids)."""
    return ArucoTracker(options.width, options.height,
                        options.dictionary or DEFAULT_DICTIONARY["aruco"], options.ids, "aruco")


def build_apriltag(options: TrackerOptions) -> ArucoTracker:
    """The ``apriltag`` tracker (the options' dictionary, else DICT_APRILTAG_36h11, and ids)."""
    return ArucoTracker(options.width, options.height,
                        options.dictionary or DEFAULT_DICTIONARY["apriltag"], options.ids,
                        "apriltag")
