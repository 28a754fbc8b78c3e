"""The visual tracking algorithm (VTA) interface (defined in :mod:`replay.tracker`, beside
the tracker registry; importable from here too)."""

from __future__ import annotations

from replay.tracker import Tracker, TrackerOptions

__all__ = ["Tracker", "TrackerOptions"]
