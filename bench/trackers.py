"""Tracker benchmarks on synthetic 640x480 frames (medians of the trackers' own ``ms``)."""

from __future__ import annotations

import numpy as np

from replay.plants import synthetic as synth
from replay.stack.tracking import BlobTracker, OrbTracker
from replay.types import Observation

W, H = 640, 480


def _median_ms(tracker: BlobTracker | OrbTracker, frames: list[Observation],
               predicted: np.ndarray | None, calls: int) -> float:
    """Median wall time of ``calls`` tracker calls over ``frames`` (round robin) [ms]."""
    times = [tracker.track(frames[i % len(frames)], predicted).ms for i in range(calls)]
    return float(np.median(times))


def bench_trackers(blob_calls: int = 200, orb_calls: int = 50) -> list[dict[str, object]]:
    """Median ms per frame of the blob tracker (with prediction) and of the ORB tracker."""
    s_star = synth.DESIRED
    frames = [Observation(k, 0, image=synth.render(s_star + 0.3 * k, 16.0, noise=2.0,
                                                   blur=1.0, seed=k)) for k in range(5)]
    blobs = _median_ms(BlobTracker(W, H), frames, s_star + 1.0, blob_calls)
    ref = synth.render(s_star, 16.0, noise=2.0, blur=0.7, seed=0)
    hom = np.array([[0.95, 0.05, 20.0], [-0.04, 0.97, -10.0], [2e-5, -3e-5, 1.0]])
    warped = [Observation(0, 0, image=synth.warp(ref, hom))]
    orb = _median_ms(OrbTracker(ref, s_star, W, H), warped, None, orb_calls)
    return [
        {"name": "tracker_blobs_synth_ms", "value": blobs, "unit": "ms (synthetic frames)"},
        {"name": "tracker_orb_ms", "value": orb, "unit": "ms"},
    ]


if __name__ == "__main__":
    for row in bench_trackers():
        print(f"{row['name']}: {row['value']:.3f} {row['unit']}")
