"""The goal from the bag: s* from the tracker on one frame (``--desired-from-frame K``,
``--desired-from-time T``), s(0) from the first frame, z* from the marker's size by PnP.

A real log rarely comes with s*; the frame where the robot stopped (``K = -1``, the last)
is the usual goal. The rule, stated in the notes: s* = the tracker's (ideal, undistorted)
features on that frame; s(0) = those on the first frame (s* if it does not track); the
desired pose p* = the marker's pose by ``cv2.solvePnP`` (``SOLVEPNP_IPPE_SQUARE``) when
the marker's side is known (one marker, its corners), else the scenario's; then R, P,
eps0 and alpha_Ef are derived for this s* and z* by the rules of :mod:`replay.stack.weights`
(q and xi_bar kept). Without a marker id or dictionary, the goal frame chooses them (the
lowest id of the first common dictionary with a marker on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from replay.config.camera import CameraModel
from replay.config.scenario import Scenario
from replay.config.topicmap import Marker
from replay.engine.build import build_tracker
from replay.errors import ConfigError, LogError, NothingTracked
from replay.log.rosmsg import Frame
from replay.plants.bags.options import GoalOptions
from replay.plants.bags.reader import Stream, decode_frame
from replay.plants.bags.truth import GoalFrame, marker_corners
from replay.se3 import pose_matrix
from replay.stack.scene import build_scene
from replay.stack.tracking import aruco
from replay.stack.weights import derive_weights
from replay.types import F64, Observation


def frame_index(count: int, k: int) -> int:
    """Frame ``k`` of ``count`` as an index (negative from the end; -1 = the last)."""
    i = k + count if k < 0 else k
    if not 0 <= i < count:
        raise ConfigError(f"--desired-from-frame {k}: the image topic has {count} "
                          f"frame{'' if count == 1 else 's'} (0 to {count - 1}, or -1 to "
                          f"-{count})")
    return i


def read_frame(path: Path, topic: str, k: int | None = None,
               t: float | None = None) -> tuple[int, int, Frame]:
    """(index, stamp [ns], message) of frame ``k``, or of the latest frame at or before
    ``t`` [s] after the first (negative: before the last)."""
    st = Stream[Frame](path, "image_topic", topic)
    try:
        if k is not None:
            want = frame_index(st.count, k)
            for i in range(want + 1):
                item = st.next()
                if item is None:
                    raise LogError(f"{path}: {topic} has {st.count} frames by the bag's index "
                                   f"but its messages end after {i} (a damaged bag?)")
                if i == want:
                    return want, item[0], item[1]
        return _at_time(st, topic, float(t if t is not None else 0.0))
    finally:
        st.close()


def _at_time(st: Stream[Frame], topic: str, t: float) -> tuple[int, int, Frame]:
    first = st.next()
    if first is None:
        raise LogError(f"{st.path}: {topic} has no frames to read")
    # t >= 0: the latest frame at or before first + t, streamed; t < 0: every frame kept
    keep = t < 0
    items: list[tuple[int, Frame]] = [first]
    best, last, i = (0, *first), first[0], 0
    target = first[0] + round(t * 1e9)
    while (item := st.next()) is not None:
        i, last = i + 1, item[0]
        if keep:
            items.append(item)
        elif item[0] <= target:
            best = (i, *item)
    length = (last - first[0]) / 1e9
    if abs(t) > length:
        raise ConfigError(f"--desired-from-time {t:g}: {topic} is {length:.3f} s long (from "
                          f"0 to {length:.3f} s after its first frame; negative: before the "
                          "last)")
    if not keep:
        return best
    target = last + round(t * 1e9)
    return [(j, *it) for j, it in enumerate(items) if it[0] <= target][-1]


def choose_marker(sc: Scenario, marker: Marker, image: np.ndarray, where: str,
                  path: Path) -> tuple[Marker, str]:
    """The marker's dictionary and ids from the goal frame when the map or the flags do
    not give both (:func:`replay.stack.tracking.aruco.find_markers`), and a note naming
    the dictionary and the ids seen."""
    family = sc.run.tracker
    if family not in aruco.DEFAULT_DICTIONARY or (marker.dictionary and marker.ids):
        return marker, ""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    names = (aruco.canonical_name(marker.dictionary),) if marker.dictionary else \
        aruco.FAMILY_ORDER[family]
    found = aruco.find_markers(gray, names)
    if found is None:
        raise NothingTracked(f"{path}: no marker on {where} (dictionaries tried: "
                             f"{', '.join(names)}); pass --marker-dict and --marker-id, or "
                             "set [marker] in the scenario or --topic-map")
    ids = marker.ids or (min(found.markers),)
    return replace(marker, dictionary=found.dictionary, ids=ids), (
        f"marker from {where}: {found.dictionary} id {', '.join(map(str, ids))} (ids seen: "
        f"{sorted(found.markers)}; pass --marker-dict and --marker-id to choose another)")


def track_frame(sc: Scenario, camera: CameraModel, marker: Marker, msg: Frame,
                where: str, reference: np.ndarray | None = None) -> tuple[F64 | None, str]:
    """The ideal features (8,) [px] the tracker finds on one frame, or None and why."""
    image, why = decode_frame(msg)
    if image is None:
        return None, f"{where} does not decode: {why}"
    tracker = build_tracker(sc, reference, camera=camera, dictionary=marker.dictionary,
                            ids=marker.ids)
    res = tracker.track(Observation(k=0, t_ns=0, image=image), None)
    if not res.ok:
        return None, f"the {tracker.name} tracker on {where}: {res.status}" + (
            f" ({res.reason})" if res.reason else "")
    return np.asarray(res.features, dtype=float), ""


def _square_pnp(corners: F64, k: F64, side_m: float) -> tuple[F64, F64]:
    """(R, t) of a square marker of side ``side_m`` [m] (origin at its centre) whose
    corners (4, 2) TL, TR, BR, BL are seen through ``k``, by IPPE_SQUARE."""
    obj = marker_corners(side_m)
    ok, rvec, tvec = cv2.solvePnP(obj, np.asarray(corners, dtype=float), k, None,
                                  flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise ConfigError("the goal frame's marker corners give no PnP pose")
    r, _ = cv2.Rodrigues(rvec)
    return np.asarray(r, dtype=float), np.asarray(tvec, dtype=float).reshape(3)


def _pose(r: F64, t: F64) -> tuple[float, ...]:
    """p = [x y z rx ry rz] of (R, t), R = Rz(rz) Ry(ry) Rx(rx) (replay.se3.rpy_matrix)."""
    ry = -math.asin(max(-1.0, min(1.0, float(r[2, 0]))))
    rx, rz = math.atan2(float(r[2, 1]), float(r[2, 2])), math.atan2(float(r[1, 0]), float(r[0, 0]))
    return (float(t[0]), float(t[1]), float(t[2]), rx, ry, rz)


def marker_pose(s_star: F64, lam: float, side_m: float) -> tuple[float, ...]:
    """p* [m, rad] of a square marker of side ``side_m`` whose corners are s* (ideal image,
    focal ``lam``, s* order TL, TR, BL, BR), by ``cv2.solvePnP`` with IPPE_SQUARE."""
    img = np.asarray(s_star, dtype=float).reshape(4, 2)[list(aruco.CORNER_ORDER)]
    k = np.array([[lam, 0.0, 0.0], [0.0, lam, 0.0], [0.0, 0.0, 1.0]])
    return _pose(*_square_pnp(img, k, side_m))


def layout_pose(corners: list[F64], side_m: float) -> tuple[float, ...]:
    """p* [m, rad] of the plane of four markers of side ``side_m`` [m], each given by its
    corners (4, 2) TL, TR, BR, BL in normalised image coordinates (x/z, y/z): each marker's
    pose by IPPE_SQUARE gives its centre C_i; the plane is the least-squares plane of the
    C_i (origin at their mean, normal oriented like the markers'), its x axis the first
    marker's projected onto it. So z* comes from the marker size and the centres' layout."""
    poses = [_square_pnp(c, np.eye(3), side_m) for c in corners]
    centres = np.array([t for _, t in poses])
    origin = centres.mean(axis=0)
    normal = np.linalg.svd(centres - origin)[2][2]
    if normal @ sum(r[:, 2] for r, _ in poses) < 0:
        normal = -normal
    x = poses[0][0][:, 0] - (poses[0][0][:, 0] @ normal) * normal
    x /= np.linalg.norm(x)
    return _pose(np.column_stack([x, np.cross(normal, x), normal]), origin)


def _goal_pose(sc: Scenario, camera: CameraModel, marker: Marker, s_star: F64,
               image: np.ndarray) -> tuple[tuple[float, ...], str]:
    """p* and how it was found: PnP on the marker (one: its corners; four: the plane of
    their poses) when its side is known, else the scenario's."""
    pose = sc.target.desired_pose
    if marker.size_m <= 0 or sc.run.tracker not in aruco.DEFAULT_DICTIONARY:
        return pose, f"z* from the scenario's p* (z = {pose[2]:g} m)"
    if len(marker.ids) <= 1:
        pose = marker_pose(s_star, sc.camera.focal_px, marker.size_m)
        return pose, f"p* by PnP on the {marker.size_m:g} m marker (z = {pose[2]:.3f} m)"
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    found = aruco.detect(aruco.detector(marker.dictionary), gray)
    corners = [camera.normalise(found[i]) for i in marker.ids]
    pose = layout_pose(corners, marker.size_m)
    return pose, (f"p* by PnP on each of the four {marker.size_m:g} m markers, the plane "
                  f"of their centres (z = {pose[2]:.3f} m)")


@dataclass(frozen=True)
class Goal:
    """The scenario with the goal from the bag, the marker used, the notes, the ORB
    reference image (the goal frame; None for the other trackers) and the goal frame (with
    the marker's pose in the camera there when PnP on one marker gave p*)."""

    scenario: Scenario
    marker: Marker
    notes: list[str]
    reference: np.ndarray | None = None
    frame: GoalFrame | None = None


def apply_goal(path: Path, topic: str, sc: Scenario, camera: CameraModel, marker: Marker,
               goal: GoalOptions) -> Goal:
    """The scenario with s*, s(0), p* and the weights from the bag (the module's rule).
    For ``orb`` the goal frame is the reference image and s* the scenario's points on it
    (the tracker's own s* on its reference would be the identity)."""
    k, t = goal.frame, goal.time
    idx, stamp, msg = read_frame(path, topic, k=k, t=t if k is None else None)
    where = f"frame {idx} of {topic} (stamped {stamp} ns)"
    image, why = decode_frame(msg)
    if image is None:
        raise NothingTracked(f"{path}: the goal {where} does not decode: {why}")
    reference = image if sc.run.tracker == "orb" else None
    marker, chosen = choose_marker(sc, marker, image, where, path)
    if reference is not None:
        s_star: F64 | None = np.asarray(sc.target.desired_features, dtype=float)
        how = f"the orb reference image is {where}; s* the scenario's points on it"
    else:
        s_star, why = track_frame(sc, camera, marker, msg, where)
        how = f"s* from the {sc.run.tracker} tracker on {where}"
    if s_star is None:
        raise NothingTracked(f"{path}: no s* from the goal frame: {why}")
    s0 = s_star
    if idx != 0:
        _, _, first = read_frame(path, topic, k=0)
        got, _ = track_frame(sc, camera, marker, first, "the first frame", reference)
        s0 = got if got is not None else s_star
    pose, depth = _goal_pose(sc, camera, marker, s_star, image)
    out = sc.replace(target={"desired_features": [float(x) for x in s_star],
                             "initial_features": [float(x) for x in s0],
                             "desired_pose": list(pose)})
    out = rederive(out)
    notes = [x for x in (chosen,) if x]
    notes.append(f"{how}; s(0) from the first frame; {depth}; R, P, eps0, alpha_Ef derived "
                 "for this s* and z* by the rules of replay/stack/weights.py (q and xi_bar kept)")
    single = marker.size_m > 0 and len(marker.ids) <= 1 and \
        sc.run.tracker in aruco.DEFAULT_DICTIONARY
    frame = GoalFrame(stamp, idx, pose_matrix(pose) if single else None)
    return Goal(out, marker, notes, reference, frame)


def rederive(sc: Scenario) -> Scenario:
    """The weights of :func:`replay.stack.weights.derive_weights` for the scenario's s* and z*."""
    z = build_scene(sc).z_star
    w = derive_weights(sc.target.desired_features, z, sc.camera.focal_px, sc.mpc.dt,
                       sc.mpc.v_max, 0.0, q=sc.mpc.q)
    return sc.replace(mpc={"r_trans": w.r_trans, "r_rot": w.r_rot, "p": w.p},
                      trigger={"eps0": w.eps0, "alpha_ef": w.alpha_ef})
