"""The synthetic plant: the kinematic plant with rendered frames (no PyBullet), and the
renderer behind it, which the tracker tests and benchmarks use too.

``SyntheticPlant`` moves the camera exactly like :class:`KinematicPlant` and renders each
frame from the true projection: the dots' radius is
``focal_px * DOT_RADIUS_M / z`` [px] (the PyBullet target's 0.02 m dots), with the
scenario's image noise and blur. It is registered as ``--plant synthetic``: a closed-loop
plant for the image trackers that runs in milliseconds a step.

The picture matches what the simulator renders: a light board carrying 4 black filled
dots, grey/black texture (small squares, text-like strokes) near the board's border and
away from the dots, and background clutter (a grey floor with dark boxes). Dots are
rendered with exact sub-pixel centres: each pixel's value is its covered area, computed
by supersampling (``SUPER`` x ``SUPER`` samples per pixel), so the ideal intensity
centroid of a dot is its centre to about 1e-3 px.

Coordinates: dot centres are given in the *paper frame* [px] (origin at the image centre
((W-1)/2, (H-1)/2) in OpenCV pixel coordinates, u right, v down).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from replay.plants.kinematic import KinematicPlant
from replay.types import F64, Observation

SUPER = 8  # supersampling factor per axis for the dot coverage
DESIRED = np.array([-61.0, -38.0, 60.0, -38.0, -56.0, 95.0, 62.0, 92.0])  # s* [px]


@dataclass(frozen=True)
class Style:
    """How a synthetic frame looks (grey levels in [0, 255])."""

    board: float = 235.0  # board grey level
    dot: float = 15.0  # dot grey level
    floor: float = 110.0  # background grey level
    texture: bool = True  # squares and strokes near the board border
    clutter: bool = True  # boxes on the floor
    board_margin: float = 2.6  # board half-size = margin * (dot spread + radius) [-]


def centre(width: int, height: int) -> tuple[float, float]:
    """The paper frame's origin in OpenCV pixel coordinates [px]."""
    return ((width - 1) / 2.0, (height - 1) / 2.0)


def to_pixels(features: F64, width: int, height: int) -> F64:
    """Paper-frame features (2n,) [px] -> (n, 2) OpenCV pixel coordinates (col, row) [px]."""
    cx, cy = centre(width, height)
    out = np.asarray(features, dtype=np.float64).reshape(-1, 2) + np.array([cx, cy])
    return np.asarray(out, dtype=np.float64)


def to_paper(points: F64, width: int, height: int) -> F64:
    """(n, 2) OpenCV pixel coordinates [px] -> paper-frame features (2n,) [px]."""
    cx, cy = centre(width, height)
    out = np.asarray(points, dtype=np.float64) - np.array([cx, cy])
    return np.asarray(out, dtype=np.float64).reshape(-1)


def _disc_coverage(x: float, y: float, r: float, shape: tuple[int, int]) -> tuple[
    tuple[int, int], NDArray[np.float64]
]:
    """Covered area in [0, 1] of a disc (centre (x, y), radius r [px]) over its patch."""
    x0, y0 = max(int(np.floor(x - r)) - 1, 0), max(int(np.floor(y - r)) - 1, 0)
    x1, y1 = min(int(np.ceil(x + r)) + 2, shape[1]), min(int(np.ceil(y + r)) + 2, shape[0])
    if x1 <= x0 or y1 <= y0:
        return (0, 0), np.zeros((0, 0))
    sub = (np.arange(SUPER) + 0.5) / SUPER - 0.5
    xs = (np.arange(x0, x1)[:, None] + sub[None, :]).reshape(-1)
    ys = (np.arange(y0, y1)[:, None] + sub[None, :]).reshape(-1)
    inside = ((xs[None, :] - x) ** 2 + (ys[:, None] - y) ** 2) <= r * r
    cov = inside.reshape(y1 - y0, SUPER, x1 - x0, SUPER).mean(axis=(1, 3))
    return (y0, x0), cov


def _texture(img: NDArray[np.float64], box: tuple[int, int, int, int], rng: np.random.Generator,
             shade: float) -> None:
    """Small squares and text-like strokes in a band along the board's border."""
    x0, y0, x1, y1 = box
    band = max(6, (min(x1 - x0, y1 - y0)) // 7)
    for _ in range(36):
        side = int(rng.integers(0, 4))
        if side < 2:
            px = int(rng.integers(x0 + 2, max(x1 - band, x0 + 3)))
            py = int(rng.integers(y0 + 2, y0 + band)) if side == 0 else int(
                rng.integers(y1 - band, y1 - 2))
        else:
            py = int(rng.integers(y0 + 2, max(y1 - band, y0 + 3)))
            px = int(rng.integers(x0 + 2, x0 + band)) if side == 2 else int(
                rng.integers(x1 - band, x1 - 2))
        s = int(rng.integers(3, max(4, band // 2)))
        grey = float(rng.uniform(0.0, shade))
        if rng.random() < 0.5:
            cv2.rectangle(img, (px, py), (px + s, py + s), grey, -1)
        else:
            tip = (px + int(rng.integers(-2 * s, 2 * s)), py + int(rng.integers(-s, s)))
            cv2.line(img, (px, py), tip, grey, 1 + int(rng.integers(0, 2)))


def _background(img: NDArray[np.float64], style: Style, rng: np.random.Generator) -> None:
    """Floor gradient and a few dark boxes."""
    h, w = img.shape
    img[:] = style.floor + np.linspace(-20.0, 20.0, h)[:, None]
    if style.clutter:
        for _ in range(5):
            x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
            bw, bh = int(rng.integers(20, 80)), int(rng.integers(20, 80))
            cv2.rectangle(img, (x, y), (x + bw, y + bh), float(rng.uniform(30, 90)), -1)


def _board(img: NDArray[np.float64], pts: F64, r: float, style: Style,
           rng: np.random.Generator) -> None:
    """The light board around the dots (an axis-aligned box scaled about their centre)."""
    c = pts.mean(axis=0)
    half = style.board_margin * (np.abs(pts - c).max(axis=0) + r)
    x0, y0 = (c - half).astype(int)
    x1, y1 = (c + half).astype(int)
    cv2.rectangle(img, (int(x0), int(y0)), (int(x1), int(y1)), style.board, -1)
    if style.texture:
        _texture(img, (int(x0), int(y0), int(x1), int(y1)), rng, style.floor)


def render(features: F64, radius: float | F64 = 16.0, width: int = 640, height: int = 480,
           noise: float = 0.0, blur: float = 0.0, seed: int = 0, style: Style | None = None,
           color: bool = True) -> NDArray[np.uint8]:
    """A frame with 4 dots at the given paper-frame centres ``features`` (8,) [px].

    ``radius`` [px] (one or per dot), ``noise`` = Gaussian sigma [grey levels], ``blur`` =
    Gaussian blur sigma [px]. Returns BGR (H, W, 3) if ``color`` else mono (H, W).
    """
    st = style or Style()
    rng = np.random.default_rng(seed)
    pts = to_pixels(features, width, height)
    radii = np.broadcast_to(np.asarray(radius, dtype=np.float64), (len(pts),))
    img = np.empty((height, width), dtype=np.float64)
    _background(img, st, rng)
    _board(img, pts, float(radii.max()), st, rng)
    for (x, y), r in zip(pts, radii, strict=True):
        (oy, ox), cov = _disc_coverage(float(x), float(y), float(r), img.shape)
        patch = img[oy:oy + cov.shape[0], ox:ox + cov.shape[1]]
        patch[:] = patch * (1.0 - cov) + st.dot * cov
    return finish(img, noise, blur, rng, color)


def finish(img: NDArray[np.float64], noise: float, blur: float, rng: np.random.Generator,
           color: bool) -> NDArray[np.uint8]:
    """Blur [px sigma], add Gaussian noise [grey levels], round to uint8, BGR if ``color``."""
    out = img
    if blur > 0.0:
        out = np.asarray(cv2.GaussianBlur(out, (0, 0), blur), dtype=np.float64)
    if noise > 0.0:
        out = out + rng.normal(0.0, noise, out.shape)
    u8 = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    if color:
        return np.ascontiguousarray(np.repeat(u8[:, :, None], 3, axis=2))
    return u8


def warp(image: NDArray[np.uint8], h: F64) -> NDArray[np.uint8]:
    """``image`` warped by the pixel homography ``h`` (3, 3), same size, border = floor."""
    hh, ww = image.shape[:2]
    out = cv2.warpPerspective(image, h, (ww, hh), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
    return np.asarray(out, dtype=np.uint8)


def map_points(h: F64, features: F64, width: int, height: int) -> F64:
    """Paper-frame features (2n,) [px] mapped by the pixel homography ``h`` (3, 3) [px]."""
    p = to_pixels(features, width, height)
    q = np.c_[p, np.ones(len(p))] @ np.asarray(h, dtype=np.float64).T
    return to_paper(q[:, :2] / q[:, 2:3], width, height)


DOT_RADIUS_M = 0.02  # [m], as the PyBullet target's dots


class SyntheticPlant(KinematicPlant):
    """:class:`KinematicPlant` with a rendered BGR frame at every step (as the PyBullet
    plant: a recording logs every frame, the audits track them all)."""

    name = "synthetic"

    def observe(self, k: int, need_image: bool) -> Observation:
        obs = super().observe(k, need_image)
        if obs.truth is None:
            return obs
        cam, nz = self.sc.camera, self.sc.noise
        radii = cam.focal_px * DOT_RADIUS_M / np.maximum(obs.truth.depths, 1e-3)
        image = render(obs.truth.features, radius=radii, width=cam.width, height=cam.height,
                       noise=nz.image_sigma, blur=nz.blur_px,
                       seed=self.sc.run.seed * 1_000_003 + k)
        return dataclasses.replace(obs, image=image, features=None)
