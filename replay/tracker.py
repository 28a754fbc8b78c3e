"""The visual tracking algorithm (VTA) interface and the tracker registry.

A tracker is a :class:`Tracker`; a :class:`TrackerFactory` builds one from
:class:`TrackerOptions` and is registered in :data:`TRACKERS` under its name (third-party
packages: entry point group ``stibvs.trackers``). The scenario's ``[run] tracker``,
``--tracker`` and ``--help`` read this registry. The built-ins (in
:mod:`replay.stack.tracking`) are registered by module path, so listing them imports
neither OpenCV nor the trackers.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from replay.registry import Registry

if TYPE_CHECKING:  # numpy is not needed to list or check tracker names (--help)
    import numpy as np
    from numpy.typing import NDArray

    from replay.types import F64, Observation, TrackResult


class Tracker(ABC):
    """Image (or measured features) and the predicted features -> a :class:`TrackResult`.

    Points keep a stable order (the order of s*). Implementations never raise on a bad
    image: a black, blank, garbled or wrong-sized frame is ``status = "bad_image"`` or
    ``"lost"`` with per-point ``valid`` flags.
    """

    name: str = ""
    #: True when :meth:`track` is a function of ``obs.image`` and ``predicted`` alone,
    #: with no state from one call to the next: a call may then be made ahead, by another
    #: process, on the same frame and prediction (:mod:`replay.engine.track_ahead`)
    image_only: bool = False

    @abstractmethod
    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """Track the target in ``obs``; ``predicted`` is s_hat(k | k_i) [px] when known."""


@dataclass(frozen=True)
class TrackerOptions:
    """What a tracker may need: the image size [px], the feature bounds [px, paper
    frame], the desired-pose reference image and its features s* (ORB-like trackers), the
    marker dictionary and ids (marker trackers), the dots' polarity and the shape test's
    residual limit (blobs)."""

    width: int
    height: int
    u_bounds: tuple[float, float]
    v_bounds: tuple[float, float]
    reference_image: NDArray[np.uint8] | None = None
    reference_features: F64 | None = None
    dictionary: str = ""  # marker trackers: the OpenCV dictionary ("" = the family's default)
    ids: tuple[int, ...] = ()  # marker trackers: one id (its 4 corners) or four (centres)
    polarity: str = "dark"  # blobs: "dark" dots on a light board, or "light" on a dark one
    blob_residual: str = "absolute"  # blobs: the ellipse residual's limit, or "relative"


class TrackerFactory(Protocol):
    """Builds a tracker; a missing requirement is a :class:`~replay.errors.ConfigError`."""

    def __call__(self, options: TrackerOptions) -> Tracker: ...


TRACKERS: Registry[TrackerFactory] = Registry("tracker", "stibvs.trackers")
TRACKERS.add("blobs", "replay.stack.tracking.blobs:build",
             "four dark dots by local threshold and connected components")
TRACKERS.add("orb", "replay.stack.tracking.orb:build",
             "ORB keypoints matched to the reference image, RANSAC homography")
TRACKERS.add("aruco", "replay.stack.tracking.aruco:build_aruco",
             "ArUco markers (OpenCV objdetect; default DICT_4X4_50)")
TRACKERS.add("apriltag", "replay.stack.tracking.aruco:build_apriltag",
             "AprilTag markers (OpenCV objdetect; default DICT_APRILTAG_36h11)")
TRACKERS.add("ideal", "replay.stack.tracking.ideal:build",
             "the plant's measured features (plants without images)")


def make_tracker(name: str, width: int, height: int, u_bounds: Sequence[float],
                 v_bounds: Sequence[float], reference_image: NDArray[np.uint8] | None = None,
                 reference_features: F64 | None = None, dictionary: str = "",
                 ids: tuple[int, ...] = (), polarity: str = "dark",
                 blob_residual: str = "absolute") -> Tracker:
    """The tracker called ``name`` (of :data:`TRACKERS`); bounds [px, paper frame].

    An unknown name, or a requirement missing (the ORB reference), is a
    :class:`~replay.errors.ConfigError`.
    """
    options = TrackerOptions(int(width), int(height), (u_bounds[0], u_bounds[1]),
                             (v_bounds[0], v_bounds[1]), reference_image, reference_features,
                             dictionary, tuple(ids), polarity, blob_residual)
    return TRACKERS.get(name)(options)
