"""The blob tracker's fast paths give the same bits as the plain ones: the
compiled per-blob arithmetic (``blob_kernel.c``) against numpy, the points' window
(:meth:`Region.blobs_near`) against the whole region, and the obvious point order against
the search over every order. Frames: the synthetic plant's renderer (noise, blur, colour,
dots of several sizes) and the shipped PyBullet reference log."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from replay.log import decode_image, open_log
from replay.plants import synthetic as synth
from replay.stack.tracking import BlobTracker, blobs, dots, matching
from replay.stack.tracking.native import blob_kernel
from replay.types import Observation

REF = Path(__file__).resolve().parents[4] / "datasets" / "logs" / "paper-self-352.mcap"
W, H = 640, 480
CENTRE = np.array([(W - 1) / 2.0, (H - 1) / 2.0])


def _plain(monkeypatch: pytest.MonkeyPatch) -> None:
    """The numpy and OpenCV paths: no compiled kernel for the tracker's modules."""
    monkeypatch.setattr(blobs, "blob_kernel", lambda: None)
    monkeypatch.setattr(dots, "blob_kernel", lambda: None)


def frames() -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(frame, prediction [px, paper frame]) over sizes, positions, noise and blur."""
    rng = np.random.default_rng(5)
    for k in range(40):
        scale = 0.5 + 0.03 * k
        true = synth.DESIRED * scale + np.tile([50.0 * np.sin(k / 3.0), 30.0 * np.cos(k / 4.0)], 4)
        frame = synth.render(true, 6.0 + 0.6 * k, noise=3.0 * (k % 3), blur=0.4 + 0.04 * k,
                             seed=k, color=k % 2 == 1)
        yield frame, true + rng.normal(0.0, [0.3, 2.0, 8.0][k % 3], 8)


def track_all(tracker: BlobTracker) -> list[np.ndarray]:
    return [tracker.track(Observation(k, 0, image=f), p).features
            for k, (f, p) in enumerate(frames())]


def same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    return all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


@pytest.mark.needs_compiler
def test_compiled_blob_arithmetic_gives_the_numpy_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    compiled = track_all(BlobTracker(W, H))
    _plain(monkeypatch)
    plain = track_all(BlobTracker(W, H))
    assert same_bits(compiled, plain)
    assert sum(int(np.isfinite(f).sum()) for f in plain) >= 8 * 35  # the frames do track


def test_windows_find_the_regions_blobs_bit_for_bit() -> None:
    decided = 0
    for frame, pred in frames():
        gray = blobs.gray_of(frame, W, H)
        assert gray is not None
        region = blobs.threshold(gray, block=W // 8)
        assert region is not None
        near = pred.reshape(-1, 2) + CENTRE
        for within in (2.0, 12.0):
            got = region.blobs_near(near, within, within + 50.0)
            if got is None:
                continue
            want = region.blobs(near, within)
            key = lambda b: (b.x, b.y)  # noqa: E731
            assert sorted(got, key=key) == sorted(want, key=key)
            decided += 1
    assert decided >= 60  # the windows decide most cases; None is the rare fallback


def test_windows_refuse_a_dot_they_cut() -> None:
    true = synth.DESIRED * 1.2
    gray = blobs.gray_of(synth.render(true, 30.0, noise=0.0, blur=0.5, seed=1), W, H)
    assert gray is not None
    region = blobs.threshold(gray, block=W // 8)
    assert region is not None
    near = true.reshape(-1, 2) + CENTRE
    assert region.blobs_near(near, 12.0, 20.0) is None  # a 30 px dot in a 20 px window
    assert region.blobs_near(near, 12.0, 60.0) is not None


def test_obvious_order_is_the_searched_order() -> None:
    rng = np.random.default_rng(2)
    taken = 0
    for k in range(400):
        pred = rng.uniform(0.0, 300.0, (4, 2))
        found = pred + rng.normal(0.0, [0.2, 3.0, 15.0, 40.0][k % 4], (4, 2))
        found = found[rng.permutation(4)]
        fast = matching._obvious_order(found, pred)
        if fast is None:
            continue
        taken += 1
        fin = np.ones(4, dtype=bool)
        cand = found[np.argsort(((found - pred.mean(axis=0)) ** 2).sum(axis=1))]
        q = cand[matching._orderings(4, 4)]
        diff = q[:, fin] - pred[fin]
        shift = diff.mean(axis=1, keepdims=True)
        cost = ((diff - shift) ** 2).sum(axis=(1, 2)) + 0.1 * (shift**2).sum(axis=(1, 2))
        assert fast.tobytes() == q[int(np.argmin(cost))].tobytes(), k
    assert taken >= 150


def test_the_reference_log_tracks_the_same_with_and_without_the_fast_paths(
        monkeypatch: pytest.MonkeyPatch) -> None:
    reader = open_log(REF)
    steps = list(reader.iter_steps())
    cam_w, cam_h = decode_image(steps[0]).shape[1], decode_image(steps[0]).shape[0]

    def run() -> list[np.ndarray]:
        tracker = BlobTracker(cam_w, cam_h)
        out = []
        for st in steps:
            truth = st.record.truth
            assert truth is not None
            pred = np.asarray(truth.features) + 0.4
            out.append(tracker.track(Observation(st.k, st.t_ns, image=decode_image(st)),
                                     pred).features)
        return out

    fast = run()
    _plain(monkeypatch)
    monkeypatch.setattr(blobs.Region, "blobs_near", lambda *a: None)
    monkeypatch.setattr(matching, "_order_of", lambda *a: None)  # no obvious order
    plain = run()
    worst = max(float(np.max(np.abs(a - b))) for a, b in zip(fast, plain, strict=True))
    assert worst <= 1e-9 and all(np.isfinite(f).all() for f in fast)
    assert not math.isnan(worst)


def _box(c: np.ndarray) -> tuple[int, int, int, int]:
    x, y, w, h = cv2.boundingRect(c)
    return x, y, w, h


@pytest.mark.needs_compiler
def test_compiled_shape_tests_give_opencvs_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    """``blob_shape`` against :func:`dots._candidate`'s OpenCV path on every outer and
    inner contour of the synthetic frames and of the reference log, whole frames and
    regions, tiny and cut contours included: the same verdict and the same bits."""
    contours = []
    images = [f for f, _ in frames()] + [decode_image(st) for st in open_log(REF).iter_steps()]
    for image in images:
        gray = blobs.gray_of(image, image.shape[1], image.shape[0])
        assert gray is not None
        for sub in (gray, gray[17:, 5:-3]):
            region = blobs.threshold(sub, block=max(15, sub.shape[1] // 8))
            assert region is not None
            found, _ = region.outlines
            contours += [(c, region.bw.shape) for c in found]
    kernel = blob_kernel()
    assert kernel is not None
    compiled, resids = [], []
    for c, shape in contours:
        compiled.append(dots._candidate(c, shape, _box(c)))
        resids.append((kernel.last_resid, c))
    _plain(monkeypatch)
    plain = [dots._candidate(c, shape, _box(c)) for c, shape in contours]
    assert compiled == plain  # tuples of floats: equal values, so equal bits but the sign of 0
    assert sum(p is not None for p in plain) > 1000 and len(plain) > 5 * 1000
    computed = [(r, c) for r, c in resids if not math.isnan(r)]
    assert len(computed) > 1000
    for r, c in computed:  # the moments behind the residual, bit for bit
        assert r == dots._shape(c)[2]


@pytest.mark.needs_compiler
def test_compiled_fill_draws_drawcontours_pixels() -> None:
    """``blob_fill`` against ``cv2.drawContours`` (filled) on every contour of the synthetic
    frames and of the reference log, in the ROI ``_refine`` gives it."""
    kernel = blob_kernel()
    assert kernel is not None
    images = [f for f, _ in frames()] + [decode_image(st) for st in open_log(REF).iter_steps()]
    compared = 0
    for image in images:
        assert image is not None
        gray = blobs.gray_of(image, image.shape[1], image.shape[0])
        assert gray is not None
        region = blobs.threshold(gray, block=max(15, gray.shape[1] // 8))
        assert region is not None
        hh, ww = region.bw.shape
        for c in region.outlines[0]:
            x0, y0, x1, y1 = dots.roi(_box(c), (0, 0, ww, hh))
            want = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.drawContours(want, [c], -1, 1, -1, offset=(-x0, -y0))
            got = kernel.fill(c, (x0, y0), y1 - y0, x1 - x0)
            assert got is not None and np.array_equal(got, want)
            compared += 1
    assert compared > 5000


@pytest.mark.needs_compiler
def test_compiled_threshold_is_opencvs() -> None:
    """``adaptive_dark`` against ``cv2.adaptiveThreshold`` on random images (uniform,
    binary, normal grey levels; 1x1 to 199x199, views with a row stride) at blocks 3 to 125:
    the same pixels; blocks of 127 and more are left to OpenCV."""
    kernel = blob_kernel()
    assert kernel is not None
    rng = np.random.default_rng(0)
    for trial in range(200):
        h, w = (int(v) for v in rng.integers(1, 200, 2))
        kind = trial % 3
        if kind == 0:
            g = rng.integers(0, 256, (h, w))
        elif kind == 1:
            g = rng.integers(0, 2, (h, w)) * 255
        else:
            g = np.clip(rng.normal(128, 60, (h, w)), 0, 255)
        big = np.zeros((h + 10, w + 10), np.uint8)
        big[5:5 + h, 5:5 + w] = g
        view = big[5:5 + h, 5:5 + w]
        for block in (3, 15, 81, 125, int(rng.integers(1, 62)) * 2 + 1):
            want = cv2.adaptiveThreshold(view, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                         cv2.THRESH_BINARY_INV, block, blobs.LOCAL_OFFSET)
            assert np.array_equal(kernel.adaptive_dark(view, block, blobs.LOCAL_OFFSET), want)
    assert kernel.adaptive_dark(view, 127, blobs.LOCAL_OFFSET) is None


@pytest.mark.needs_compiler
def test_the_threshold_of_a_rectangle_is_the_whole_masks() -> None:
    """``adaptive_dark_rect`` writes the whole mask's pixels in its rectangle (borders
    replicated at the image's edges, not the rectangle's) and nothing outside it, at random
    rectangles (edges and corners included) of random images and blocks."""
    kernel = blob_kernel()
    assert kernel is not None
    rng = np.random.default_rng(1)
    for trial in range(300):
        h, w = (int(v) for v in rng.integers(1, 160, 2))
        g = np.clip(rng.normal(128, 70, (h + 6, w + 6)), 0, 255).astype(np.uint8)
        view = g[3:3 + h, 3:3 + w]
        block = int(rng.integers(1, 63)) * 2 + 1
        whole = kernel.adaptive_dark(view, block, blobs.LOCAL_OFFSET)
        x0, x1 = sorted(int(v) for v in rng.integers(0, w + 1, 2))
        y0, y1 = sorted(int(v) for v in rng.integers(0, h + 1, 2))
        if trial % 4 == 0:
            x0, y0 = 0, 0
        elif trial % 4 == 1:
            x1, y1 = w, h
        x1, y1 = max(x1, x0 + 1), max(y1, y0 + 1)
        if x1 > w or y1 > h:
            continue
        out = np.full((h, w), 7, np.uint8)
        assert kernel.adaptive_dark_rect(view, block, blobs.LOCAL_OFFSET, (x0, y0, x1, y1), out)
        assert np.array_equal(out[y0:y1, x0:x1], whole[y0:y1, x0:x1])
        out[y0:y1, x0:x1] = 7
        assert (out == 7).all()
    out = np.zeros((4, 4), np.uint8)
    assert not kernel.adaptive_dark_rect(np.zeros((4, 4), np.uint8), 15, 5, (0, 0, 5, 4), out)
