"""Tracking ahead: when the engine takes a call made by the reading process."""

from __future__ import annotations

import numpy as np

from replay.engine.engine import accept, token
from replay.stack.tracking.blobs import BlobTracker
from replay.stack.tracking.ideal import IdealTracker
from replay.types import Observation, TrackedAhead, TrackResult

RESULT = TrackResult(features=np.zeros(8), valid=(True,) * 4, status="ok", ms=1.0)


def obs_with(tracker: object, predicted: np.ndarray | None) -> Observation:
    pb = None if predicted is None else predicted.tobytes()
    return Observation(0, 0, tracked_ahead=TrackedAhead(id(tracker), pb, RESULT))


def test_taken_for_the_same_tracker_and_prediction_bytes() -> None:
    tr = BlobTracker(160, 120)
    pred = np.linspace(-50.0, 50.0, 8)
    assert token(tr) == id(tr)
    got = accept(obs_with(tr, pred), tr, pred.copy())
    assert got is not None and got.result is RESULT
    assert accept(obs_with(tr, None), tr, None) is not None  # no prediction: an acquisition


def test_refused_otherwise() -> None:
    tr, other = BlobTracker(160, 120), BlobTracker(160, 120)
    pred = np.linspace(-50.0, 50.0, 8)
    nudged = pred.copy()
    nudged[3] = np.nextafter(nudged[3], np.inf)  # one ulp: another call
    assert accept(obs_with(tr, pred), tr, nudged) is None
    assert accept(obs_with(tr, pred), tr, None) is None
    assert accept(obs_with(tr, None), tr, pred) is None
    assert accept(obs_with(other, pred), tr, pred) is None  # another tracker's call
    assert accept(Observation(0, 0), tr, pred) is None  # nothing made ahead
    ideal = IdealTracker((-80.0, 80.0), (-60.0, 60.0))  # reads obs.features: never ahead
    assert not ideal.image_only
    assert accept(obs_with(ideal, pred), ideal, pred) is None
