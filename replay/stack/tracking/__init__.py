"""The visual tracking algorithms (VTA): dots, ORB + homography, ArUco/AprilTag markers, and
the ideal tracker.

They are registered in :data:`replay.tracker.TRACKERS` (one ``build`` factory per module).
"""

from __future__ import annotations

from replay.stack.tracking.aruco import ArucoTracker
from replay.stack.tracking.blobs import BlobTracker
from replay.stack.tracking.ideal import IdealTracker
from replay.stack.tracking.orb import OrbTracker
from replay.tracker import Tracker, make_tracker

__all__ = ["ArucoTracker", "BlobTracker", "IdealTracker", "OrbTracker", "Tracker", "make_tracker"]
