"""The marker tracker: ArUco and AprilTag markers (``cv2.aruco``, OpenCV 5 API).

The four points are either the four corners of one marker (``ids = (i,)``), in the order
of s* (top-left, top-right, bottom-left, bottom-right of the marker as printed), or the
centres of four markers (``ids = (a, b, c, d)``, in s* order; a centre is the crossing of
the marker's diagonals, exact under perspective). With ``ids = ()`` the lowest id found
in the frame is taken. Corners are refined to sub-pixel accuracy
(``CORNER_REFINE_SUBPIX``). A marker that is not found is a lost point with its reason
("marker 7 (DICT_4X4_50) not found; found ids [2, 5]").

Without a dictionary, :func:`find_markers` searches a frame with every dictionary of
:data:`SEARCHED`: the ``_1000`` ArUco sets (a smaller set, ``DICT_5X5_100``, is the first
entries of its ``_1000`` set, so its markers keep their ids), ``DICT_ARUCO_ORIGINAL``, the
AprilTag families and ``DICT_ARUCO_MIP_36h12``. A marker of one dictionary is sometimes also
read by another (a 7x7 marker sampled on a 4x4 grid, a 4x4 ArUco marker within the error
correction of a 16h5 tag), so each quad found is given to the dictionary whose code its
sampled bits match with the fewest errors, the finer grid first on a tie
(:func:`bit_errors`). A few codes are in two dictionaries (16h5 id 16 is 4X4_1000 id
227): they go to the dictionary searched first, the tracker's family's
(:data:`FAMILY_ORDER`).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass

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
#: the dictionaries searched when none is given (module docstring), ArUco first
SEARCHED = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000",
            "DICT_ARUCO_ORIGINAL", "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9",
            "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11", "DICT_ARUCO_MIP_36h12")
#: the search order of each family: its own dictionaries first (the order breaks ties only)
FAMILY_ORDER = {"aruco": SEARCHED, "apriltag": (*SEARCHED[5:], *SEARCHED[:5])}
CELL_PX = 8  # the side of one cell of a marker's grid when its bits are sampled [px]


def _spellings() -> dict[str, str]:
    """Upper-case name -> the ``cv2.aruco`` spelling (``DICT_APRILTAG_36h11`` over its
    upper-case alias ``DICT_APRILTAG_36H11``)."""
    names = [n for n in dir(cv2.aruco) if n.startswith("DICT_")
             and isinstance(getattr(cv2.aruco, n), int)]
    return {n.upper(): n for n in sorted(names, key=lambda n: not n.isupper())}


SPELLINGS = _spellings()


def canonical_name(name: str) -> str:
    """The ``cv2.aruco`` name of a dictionary given in any case, with or without ``DICT_``
    (``5x5_1000`` -> ``DICT_5X5_1000``); unknown = :class:`ConfigError`."""
    key = name.strip().upper()
    key = key if key.startswith("DICT_") else f"DICT_{key}"
    if key not in SPELLINGS:
        raise ConfigError(f"marker dictionary {name!r} is not one of "
                          f"{', '.join(sorted(set(SPELLINGS.values())))}")
    return SPELLINGS[key]


def dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined ``cv2.aruco`` dictionary ``name`` (:func:`canonical_name`)."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, canonical_name(name)))


@functools.lru_cache(maxsize=32)
def detector(name: str) -> cv2.aruco.ArucoDetector:
    """A detector for dictionary ``name`` with sub-pixel corner refinement (one per name:
    detection does not change it)."""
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


def bit_errors(gray: np.ndarray, corners: F64, name: str, marker_id: int) -> int:
    """How many cells of the quad ``corners`` (4, 2) [px] (TL, TR, BR, BL) differ from
    marker ``marker_id`` of dictionary ``name``: the quad warped to the dictionary's grid
    (with its black border), Otsu's threshold, each cell's centre read; a white border cell
    counts as an error, the inner bits by ``Dictionary.getDistanceToId`` (any rotation)."""
    d = dictionary(name)
    n = int(d.markerSize)
    side = (n + 2) * CELL_PX
    dst = np.array([[0, 0], [side - 1, 0], [side - 1, side - 1], [0, side - 1]], np.float32)
    h = cv2.getPerspectiveTransform(np.asarray(corners, dtype=np.float32), dst)
    warp = cv2.warpPerspective(gray, h, (side, side), flags=cv2.INTER_LINEAR)
    _, bw = cv2.threshold(warp, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    q = CELL_PX // 4
    cells = np.asarray(bw).reshape(n + 2, CELL_PX, n + 2, CELL_PX)[:, q:-q, :, q:-q]
    white = cells.mean(axis=(1, 3)) > 127
    border = int(white.sum() - white[1:-1, 1:-1].sum())
    bits = white[1:-1, 1:-1].astype(np.uint8)
    return border + int(d.getDistanceToId(bits, int(marker_id), True))


@dataclass(frozen=True)
class Found:
    """The markers of one frame: the dictionary that won the most quads, its markers (id
    -> corners (4, 2) [px], TL, TR, BR, BL) and the dictionaries searched."""

    dictionary: str
    markers: dict[int, F64]
    searched: tuple[str, ...]

    def describe(self) -> str:
        """``DICT_5X5_1000 ids [3, 120]``."""
        return f"{self.dictionary} ids {sorted(self.markers)}"


def find_markers(gray: np.ndarray, names: tuple[str, ...] = SEARCHED) -> Found | None:
    """The markers on ``gray`` with the dictionary they belong to (module docstring), None
    when no dictionary of ``names`` finds one."""
    cands = [(name, i, c) for name in names for i, c in detect(detector(name), gray).items()]
    quads: list[list[tuple[str, int, F64]]] = []
    for cand in cands:
        home = next((q for q in quads if _same_quad(q[0][2], cand[2])), None)
        if home is None:
            quads.append([cand])
        else:
            home.append(cand)
    if not quads:
        return None
    order = {n: k for k, n in enumerate(names)}
    best = [min(q, key=lambda c: (bit_errors(gray, c[2], c[0], c[1]),
                                  -int(dictionary(c[0]).markerSize), order[c[0]]))
            for q in quads]
    wins = {n: sum(b[0] == n for b in best) for n in names}
    name = max(names, key=lambda n: (wins[n], -order[n]))
    return Found(name, {i: c for n, i, c in best if n == name}, names)


def _same_quad(a: F64, b: F64) -> bool:
    """Two detections of one quad: centres closer than a quarter of the side."""
    side = float(np.linalg.norm(a[1] - a[0]) + np.linalg.norm(a[2] - a[1])) / 2
    return float(np.linalg.norm(a.mean(axis=0) - b.mean(axis=0))) < side / 4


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
        self.dictionary_name = canonical_name(dictionary_name)
        self.ids = tuple(int(i) for i in ids)
        self._det = detector(self.dictionary_name)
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
