"""The shape test's ellipse-residual limit (``run.blob_residual``): ``relative`` finds large
dots under strong pixel noise, where the fixed 0.9 px limit drops some, and still rejects
squares; the compiled kernel gives the numpy bits in both modes."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.engine.build import build_monitor, build_tracker
from replay.plants import synthetic as synth
from replay.stack.tracking import BlobTracker, blobs, dots
from replay.types import Observation
from tests.replay.stack.tracking.test_blob_kernel import same_bits, track_all

W, H = 640, 480
PAPER = Path(__file__).resolve().parents[4] / "datasets" / "scenarios" / "paper.toml"


def plain_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The numpy and OpenCV paths: no compiled kernel for the tracker's modules."""
    monkeypatch.setattr(blobs, "blob_kernel", lambda: None)
    monkeypatch.setattr(dots, "blob_kernel", lambda: None)


def noisy_frames(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(mono frame, true features [px]): dots of radius 20 px, 8 grey levels of noise and
    1.2 px of blur (the disturbance scenario's camera)."""
    rng = np.random.default_rng(11)
    out = []
    for seed in range(n):
        f = synth.DESIRED + rng.uniform(-3.0, 3.0, 8)
        out.append((synth.render(f, 20.0, noise=8.0, blur=1.2, seed=seed, color=False), f))
    return out


def test_resid_limit_grows_with_the_radius_only_when_relative() -> None:
    big = math.pi * 30.0**2  # radius 30 px
    assert dots.resid_limit(big, 0.0) == dots.MAX_ELLIPSE_RESID
    assert dots.resid_limit(big, dots.RESID_PER_RADIUS) == pytest.approx(3.0)
    small = math.pi * 5.0**2  # 0.1 x 5 px is below the fixed limit
    assert dots.resid_limit(small, dots.RESID_PER_RADIUS) == dots.MAX_ELLIPSE_RESID


def test_relative_limit_tracks_every_noisy_frame() -> None:
    frames = noisy_frames(30)
    rel, ab = BlobTracker(W, H, residual="relative"), BlobTracker(W, H)
    dropped = 0
    for k, (img, f) in enumerate(frames):
        r = rel.track(Observation(k, 0, image=img), f + 1.0)
        assert r.ok and np.abs(r.features - f).max() <= 0.3
        dropped += not ab.track(Observation(k, 0, image=img), f + 1.0).ok
    assert dropped >= 1  # what the option is for: the fixed limit drops some (2 of 30)


@pytest.mark.parametrize("side", [24, 32, 44])
def test_relative_limit_still_rejects_squares(side: int) -> None:
    rng = np.random.default_rng(side)
    for seed in range(5):
        img = np.full((H, W), 200.0)
        c = (320.0 + rng.uniform(-1, 1), 240.0 + rng.uniform(-1, 1))
        box = cv2.boxPoints((c, (float(side), float(side)), float(rng.uniform(0, 45))))
        cv2.fillPoly(img, [np.round(box * 16).astype(np.int32)], 10.0, shift=4)
        img = cv2.GaussianBlur(img, (0, 0), 1.2) + rng.normal(0.0, 8.0, img.shape)
        gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
        found = blobs.detect(gray, block=W // 8, resid_rel=dots.RESID_PER_RADIUS)
        assert not any(math.dist((b.x, b.y), c) < side / 2 for b in found), seed


@pytest.mark.needs_compiler
def test_compiled_relative_limit_gives_the_numpy_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    compiled = track_all(BlobTracker(W, H, residual="relative"))
    noisy = [BlobTracker(W, H, residual="relative").track(Observation(k, 0, image=img), f)
             .features for k, (img, f) in enumerate(noisy_frames(10))]
    plain_paths(monkeypatch)
    assert same_bits(compiled, track_all(BlobTracker(W, H, residual="relative")))
    plain = [BlobTracker(W, H, residual="relative").track(Observation(k, 0, image=img), f)
             .features for k, (img, f) in enumerate(noisy_frames(10))]
    assert same_bits(noisy, plain)


def test_scenario_key_reaches_the_tracker_and_the_monitor_and_the_hash() -> None:
    paper = load_scenario(PAPER)
    assert paper.run.blob_residual == "absolute"
    rel = paper.replace(run={"blob_residual": "relative"})
    assert rel.controller_hash() != paper.controller_hash()
    for tracker in (build_tracker(rel), build_monitor(rel)):
        assert isinstance(tracker, BlobTracker) and tracker.residual == "relative"
    with pytest.raises(ValueError, match="blob residual 'loose'"):
        BlobTracker(W, H, residual="loose")
