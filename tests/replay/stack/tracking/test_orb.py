"""The ORB + homography tracker on a perspective-warped reference frame."""

from __future__ import annotations

import numpy as np
import pytest

from replay.errors import ConfigError
from replay.plants import synthetic as synth
from replay.stack.tracking import OrbTracker
from replay.types import Observation

W, H = 640, 480
S_STAR = synth.DESIRED


@pytest.fixture(scope="module")
def ref() -> np.ndarray:
    return synth.render(S_STAR, 16.0, noise=2.0, blur=0.7, seed=0)


@pytest.fixture(scope="module")
def tracker(ref: np.ndarray) -> OrbTracker:
    return OrbTracker(ref, S_STAR, W, H)


@pytest.mark.parametrize(
    "hom",
    [
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        [[0.95, 0.05, 20.0], [-0.04, 0.97, -10.0], [2e-5, -3e-5, 1.0]],
        [[0.9, -0.12, 45.0], [0.1, 0.92, 15.0], [1e-4, 5e-5, 1.0]],
    ],
)
def test_recovers_warped_points(tracker: OrbTracker, ref: np.ndarray, hom: list[list[float]]
                                ) -> None:
    h = np.array(hom)
    img = synth.warp(ref, h)
    r = tracker.track(Observation(0, 0, image=img), None)
    expected = synth.map_points(h, S_STAR, W, H)
    assert r.status == "ok"
    assert float(np.abs(r.features - expected).max()) <= 1.0


def test_point_mapped_outside_is_invalid(ref: np.ndarray) -> None:
    f = S_STAR.copy()
    f[1] = -300.0  # a reference point above the image
    tr = OrbTracker(ref, f, W, H)
    r = tr.track(Observation(0, 0, image=ref), None)
    assert r.valid == (False, True, True, True) and r.status == "partial"


def test_garbage_is_lost(tracker: OrbTracker) -> None:
    rng = np.random.default_rng(1)
    for img in (rng.integers(0, 256, (H, W, 3), dtype=np.uint8), np.zeros((H, W), np.uint8),
                np.full((H, W, 3), 255, np.uint8)):
        r = tracker.track(Observation(0, 0, image=img), None)
        assert r.status == "lost" and not any(r.valid) and np.isnan(r.features).all()
    for bad in (None, np.zeros((10, 10), np.uint8)):
        assert tracker.track(Observation(0, 0, image=bad), None).status == "bad_image"


def test_reference_without_texture_is_config_error() -> None:
    with pytest.raises(ConfigError):
        OrbTracker(np.full((H, W), 200, np.uint8), S_STAR, W, H)
    with pytest.raises(ConfigError):
        OrbTracker(np.zeros((10, 10), np.uint8), S_STAR, W, H)
