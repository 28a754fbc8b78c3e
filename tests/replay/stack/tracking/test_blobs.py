"""The dot tracker on synthetic frames: sub-pixel accuracy, occlusion, bad images."""

from __future__ import annotations

import numpy as np
import pytest

from replay.plants import synthetic as synth
from replay.stack.tracking import BlobTracker
from replay.stack.tracking.matching import order_layout
from replay.types import Observation

W, H = 640, 480
S_STAR = synth.DESIRED
S0 = np.array([-68.0, -196.0, -25.0, -177.0, -84.0, -136.0, -41.0, -122.0])


def obs(image: object) -> Observation:
    return Observation(0, 0, image=image)  # type: ignore[arg-type]


def _err(features: np.ndarray, truth: np.ndarray) -> float:
    return float(np.abs(features - truth).max())


@pytest.mark.parametrize("radius", [8.0, 16.0, 25.0])
def test_subpixel_clean(radius: float) -> None:
    rng = np.random.default_rng(int(radius))
    tr = BlobTracker(W, H)
    for seed in range(4):
        f = S_STAR + rng.uniform(-2.0, 2.0, 8)
        img = synth.render(f, radius, seed=seed)
        for pred in (f + rng.uniform(-8.0, 8.0, 8), None):
            r = tr.track(obs(img), pred)
            assert r.status == "ok"
            assert _err(r.features, f) <= 0.2


@pytest.mark.parametrize(("feats", "radius"), [(S_STAR, 16.0), (S0, 6.0)])
def test_subpixel_noise_and_blur(feats: np.ndarray, radius: float) -> None:
    rng = np.random.default_rng(7)
    tr = BlobTracker(W, H)
    for seed in range(4):
        f = feats + rng.uniform(-1.0, 1.0, 8)
        img = synth.render(f, radius, noise=2.0, blur=1.2, seed=seed)
        r = tr.track(obs(img), f + rng.uniform(-5.0, 5.0, 8))
        assert r.ok and _err(r.features, f) <= 0.2


def test_acquire_orders_like_s_star() -> None:
    img = synth.render(S0 + 0.37, 6.0, noise=2.0, blur=1.0, seed=3)
    r = BlobTracker(W, H).track(obs(img), None)
    assert r.ok and _err(r.features, S0 + 0.37) <= 0.2


def test_order_layout_tl_tr_bl_br() -> None:
    p = np.array([[10.0, 90.0], [90.0, 10.0], [95.0, 92.0], [8.0, 12.0]])
    np.testing.assert_array_equal(order_layout(p), p[[3, 1, 0, 2]])


def test_occluded_dot_is_invalid() -> None:
    img = synth.render(S_STAR, 16.0, noise=2.0, seed=1, color=False).copy()
    x, y = synth.to_pixels(S_STAR, W, H)[1].astype(int)
    img[y - 22:y + 22, x - 22:x + 22] = 235  # a board-coloured occluder over dot 2
    r = BlobTracker(W, H).track(obs(img), S_STAR + 1.0)
    assert r.status == "partial" and r.valid == (True, False, True, True)
    assert np.isnan(r.features[2:4]).all()
    ok = np.r_[0:2, 4:8]
    assert _err(r.features[ok], S_STAR[ok]) <= 0.2


def test_dot_outside_image_is_invalid() -> None:
    f = S_STAR + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 245.0])  # dot 4 below the image
    img = synth.render(f, 16.0, seed=2)
    r = BlobTracker(W, H).track(obs(img), f)
    assert r.valid == (True, True, True, False) and r.status == "partial"
    half_out = S_STAR + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 140.0])  # cut by the edge
    r = BlobTracker(W, H).track(obs(synth.render(half_out, 16.0, seed=2)), half_out)
    assert r.valid == (True, True, True, False)


def test_stable_order_under_prediction() -> None:
    tr = BlobTracker(W, H)
    f = S_STAR.copy()
    for seed in range(6):  # the target drifts; each step uses the last result
        step = np.tile([3.0, -2.0], 4)
        img = synth.render(f + step, 14.0, noise=2.0, blur=0.8, seed=seed)
        r = tr.track(obs(img), f)
        assert r.ok and _err(r.features, f + step) <= 0.2
        f = r.features


def test_close_points_are_not_swapped() -> None:
    f = np.array([-20.0, -20.0, 20.0, -20.0, -20.0, 20.0, 20.0, 20.0])
    img = synth.render(f, 6.0, seed=4)
    pred = f + np.tile([6.0, 4.0], 4)  # off by ~7 px, inside window_px of two dots
    r = BlobTracker(W, H, window_px=60.0).track(obs(img), pred)
    assert r.ok and _err(r.features, f) <= 0.2


@pytest.mark.parametrize("pred", [None, S_STAR])
def test_bad_images_never_raise(pred: np.ndarray | None) -> None:
    tr = BlobTracker(W, H)
    rng = np.random.default_rng(0)
    lost = [
        np.zeros((H, W, 3), np.uint8),
        np.full((H, W), 255, np.uint8),
        rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
        rng.integers(0, 256, (H, W), dtype=np.uint8),
    ]
    for img in lost:
        r = tr.track(obs(img), pred)
        assert r.status == "lost" and not any(r.valid) and np.isnan(r.features).all()
    bad = [None, np.zeros((240, 320, 3), np.uint8), np.zeros((H, W, 3), np.float32),
           np.zeros((H, W, 4), np.uint8), np.zeros(10, np.uint8), "not an image"]
    for img in bad:
        r = tr.track(obs(img), pred)
        assert r.status == "bad_image" and r.features.shape == (8,) and not any(r.valid)


def test_nan_prediction_falls_back_to_search() -> None:
    img = synth.render(S_STAR, 16.0, seed=5)
    r = BlobTracker(W, H).track(obs(img), np.full(8, np.nan))
    assert r.ok and _err(r.features, S_STAR) <= 0.2


def test_shaded_board_does_not_bias_the_centres() -> None:
    """A board lit unevenly (a 150 grey-level ramp across the image, as the renderer's
    shading gives) must not pull the weighted centroids towards the darker side (a single
    background level gave 0.63 px here)."""
    img = synth.render(S_STAR, 16.0, seed=3).astype(np.float64)
    ramp = np.linspace(0.0, 150.0, W)[None, :, None] + np.linspace(0.0, 75.0, H)[:, None, None]
    shaded = np.clip(img - ramp, 0, 255).astype(np.uint8)
    r = BlobTracker(W, H).track(obs(shaded), S_STAR + 1.0)
    assert r.ok and _err(r.features, S_STAR) <= 0.2
