"""The ideal tracker, for plants without images (the kinematic plant).

It returns the plant's measured features (``obs.features``, already noisy) as tracked;
a point is invalid if it is not finite or lies outside the image bounds (inclusive).
"""

from __future__ import annotations

import time

import numpy as np

from replay.stack.tracking.base import Tracker, TrackerOptions
from replay.stack.tracking.blobs import finish
from replay.types import F64, Observation, TrackResult

N_POINTS = 4


class IdealTracker(Tracker):
    """``obs.features`` within ``u_bounds`` x ``v_bounds`` [px, paper frame]."""

    name = "ideal"

    def __init__(self, u_bounds: tuple[float, float], v_bounds: tuple[float, float]) -> None:
        self.u_bounds = (float(u_bounds[0]), float(u_bounds[1]))
        self.v_bounds = (float(v_bounds[0]), float(v_bounds[1]))

    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """The measured features, with out-of-bounds or non-finite points invalid."""
        t0, c0 = time.perf_counter(), time.process_time()
        if obs.features is None:
            return finish(np.full(2 * N_POINTS, np.nan), [False] * N_POINTS, t0, c0, "lost")
        p = np.asarray(obs.features, dtype=np.float64).reshape(-1, 2)
        u, v = p[:, 0], p[:, 1]
        ok = np.isfinite(p).all(axis=1)
        ok &= (u >= self.u_bounds[0]) & (u <= self.u_bounds[1])
        ok &= (v >= self.v_bounds[0]) & (v <= self.v_bounds[1])
        return finish(p.reshape(-1), [bool(x) for x in ok], t0, c0)


def build(options: TrackerOptions) -> IdealTracker:
    """The ``ideal`` tracker within the feature bounds."""
    return IdealTracker(options.u_bounds, options.v_bounds)
