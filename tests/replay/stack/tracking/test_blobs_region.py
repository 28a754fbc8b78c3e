"""The blob tracker's search around the predicted features against the whole frame, on
the frames of the shipped reference log (rendered by PyBullet)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.log import decode_image, open_log
from replay.log.provenance import logged_scenario
from replay.stack.tracking import BlobTracker
from replay.stack.tracking.blobs import detect, gray_of
from replay.stack.tracking.matching import acquire, match_order
from replay.types import Observation

REF = Path(__file__).resolve().parents[4] / "datasets" / "logs" / "paper-self-352.mcap"
TOL_PX = 0.01  # the region search keeps the full frame's sub-pixel centres


def test_region_search_matches_the_full_frame_on_the_reference_log() -> None:
    reader = open_log(REF)
    sc = logged_scenario(reader)
    cam = sc.camera
    tracker = BlobTracker(cam.width, cam.height)
    centre = np.array([(cam.width - 1) / 2.0, (cam.height - 1) / 2.0])
    compared = 0
    for step in reader.iter_steps():
        image, truth = decode_image(step), step.record.truth
        assert image is not None and truth is not None
        # predicted = the true features off by 1.5 px: the region search, not the frame
        pred = np.asarray(truth.features) + 1.5
        got = tracker.track(Observation(step.k, step.t_ns, image=image), pred)
        gray = gray_of(image, cam.width, cam.height)
        assert gray is not None
        full = acquire(detect(gray, block=tracker.block))
        assert full is not None and got.ok, step.k
        want = match_order(full, pred.reshape(-1, 2) + centre) - centre
        assert np.max(np.abs(got.features - want.reshape(-1))) <= TOL_PX, step.k
        compared += 1
    assert compared == reader.steps  # every frame of the log has its four dots
