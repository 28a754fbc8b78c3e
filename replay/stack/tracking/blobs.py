"""The dot tracker: 4 black filled circles on a light board (``polarity="dark"``, the
default), or 4 light circles on a dark board (``polarity="light"``: the frame's grey
levels are inverted first, then everything below applies unchanged).

Per call: grayscale, a local threshold (:func:`binarize`: darker than the mean of the
neighbourhood), the contours of the dark mask, and for each the shape tests and the
sub-pixel centre of :mod:`replay.stack.tracking.dots`; the points take their dots as
:mod:`replay.stack.tracking.matching` says.

With a prediction, the region is the bounding box of the predicted points expanded by
``window_px`` + ``MAX_RADIUS``; the blobs within ``NEAR_PX`` of a predicted point are
refined first, and only when they do not give every point its dot, those within
``window_px`` (a replay's prediction is mostly within a pixel). The first search
thresholds and looks for contours only in the bounding rectangle of a window around each
point (:meth:`Region.blobs_near`, the same blobs bit for bit, else the whole region).
Where a C compiler is found, the threshold and the per-blob arithmetic run in
``blob_kernel.c`` with the same bits as the OpenCV and numpy code
(:mod:`replay.stack.tracking.native`). The points take their blobs in the
prediction's order. Without a prediction (first frame, reacquisition) the whole image is
searched (:func:`replay.stack.tracking.matching.acquire`); that ordering assumes the
target's in-image rotation is below 45 deg.

Blobs touching the processed region's border (a dot leaving the image) are rejected, so a
dot cut by the image border is an invalid point, never a biased one.
"""

from __future__ import annotations

import functools
import math
import time

import cv2
import numpy as np
from cv2.typing import MatLike

from replay.stack.tracking.base import Tracker, TrackerOptions
from replay.stack.tracking.dots import (
    CLIPPED,
    RESID_PER_RADIUS,
    U8,
    Addresses,
    Blob,
    Contour,
    box_ok,
    boxes_ok,
    dot,
    roi,
)
from replay.stack.tracking.matching import N_POINTS, acquire, assign, match_order
from replay.stack.tracking.native import blob_kernel
from replay.types import F64, Observation, TrackResult

MAX_RADIUS = 40.0  # largest dot radius searched around a prediction [px]
NEAR_PX = 12.0  # first search radius around a prediction [px] (then window_px)
DOT_SPACING_RATIO = 0.20  # dot radius / smallest dot spacing the near windows hold [-]
LOCAL_OFFSET = 25  # a dot is this much darker than its neighbourhood mean [grey levels]
MAX_BLOBS = 64  # blobs refined per call, at most


def gray_of(image: object, width: int, height: int) -> U8 | None:
    """The image as a 2-D uint8 array, or None if it is not a (H, W[, 1|3]) uint8 frame."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        return None
    if image.shape[:2] != (height, width):
        return None
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    return None


def valid_image(image: object, width: int, height: int) -> bool:
    """True if ``image`` is a (H, W), (H, W, 1) or (H, W, 3) uint8 array."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        return False
    if image.shape[:2] != (height, width):
        return False
    return image.ndim == 2 or (image.ndim == 3 and image.shape[2] in (1, 3))


def image_fault(image: object, width: int, height: int) -> str:
    """Why ``image`` is not a (height, width[, 1|3]) uint8 frame (for a bad_image reason)."""
    if not isinstance(image, np.ndarray):
        return "no image"
    h, w = image.shape[:2] if image.ndim >= 2 else (0, 0)
    if (h, w) != (height, width):
        return f"frame {w}x{h} px, the camera is {width}x{height} px"
    return f"frame of shape {image.shape} and type {image.dtype}, expected uint8 mono or BGR"


def finish(features: F64, valid: list[bool], t0: float, c0: float,
           status: str | None = None, reason: str = "") -> TrackResult:
    """A :class:`TrackResult` with NaN at invalid points, the status from ``valid`` unless
    given, and the wall/CPU time since ``t0`` (perf_counter) / ``c0`` (process_time) [ms]."""
    f = np.array(features, dtype=np.float64).reshape(-1, 2)
    if not all(valid):
        f[~np.asarray(valid, dtype=bool)] = np.nan
    if status is None:
        n_ok = sum(valid)
        status = "ok" if n_ok == len(valid) else ("lost" if n_ok == 0 else "partial")
    return TrackResult(
        features=f.reshape(-1),
        valid=tuple(bool(v) for v in valid),
        status=status,
        ms=(time.perf_counter() - t0) * 1e3,
        cpu_ms=(time.process_time() - c0) * 1e3,
        reason=reason,
    )


def odd_block(block: int) -> int:
    """The local threshold's block [px]: ``block`` made odd, at least 3."""
    return max(3, block | 1)


def binarize(gray: U8, block: int) -> U8:
    """Dark-on-light mask: a pixel is "dark" when it is ``LOCAL_OFFSET`` grey levels below
    the mean of its ``block`` x ``block`` neighbourhood (:func:`odd_block`). A local
    threshold, because a rendered or real board is shaded (a global Otsu level merges the
    dots on its darker half with the board)."""
    blk = odd_block(block)
    kernel = blob_kernel()
    dark = kernel.adaptive_dark(gray, blk, LOCAL_OFFSET) if kernel is not None else None
    if dark is not None:  # cv2.adaptiveThreshold's pixels (blob_kernel.c)
        return np.asarray(dark, np.uint8)
    return np.asarray(cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                            cv2.THRESH_BINARY_INV, blk, LOCAL_OFFSET), np.uint8)


class Region:
    """A thresholded region of a frame: its grey levels, the dark mask of :func:`binarize`
    (``block`` [px]), its top-left pixel in the whole image and the shape test's residual
    limit per px of radius (``resid_rel``, :func:`replay.stack.tracking.dots.resid_limit`).
    The mask is made whole when :attr:`bw` is first asked; :meth:`prepare` makes it in a
    rectangle alone (the same pixels: the near windows of :meth:`blobs_near` read nothing
    else); the contours are found when first asked."""

    def __init__(self, gray: U8, offset: tuple[int, int], block: int,
                 resid_rel: float = 0.0) -> None:
        self.gray, self.offset, self.block, self.resid_rel = gray, offset, block, resid_rel
        self._part: U8 | None = None  # the mask in ``_rect`` alone
        self._rect = (0, 0, 0, 0)

    @functools.cached_property
    def bw(self) -> U8:
        """The whole dark mask."""
        return binarize(self.gray, self.block)

    def prepare(self, rect: tuple[int, int, int, int]) -> None:
        """Make the mask in ``rect`` (x0, y0, x1, y1) [region pixels] alone, where the
        compiled kernel can and the whole mask is not made yet (:meth:`window_mask`)."""
        kernel = blob_kernel()
        if "bw" in self.__dict__ or kernel is None:
            return
        part = np.empty(self.gray.shape, np.uint8)
        if kernel.adaptive_dark_rect(self.gray, odd_block(self.block), LOCAL_OFFSET, rect,
                                     part):
            self._part, self._rect = part, rect

    def window_mask(self, win: tuple[int, int, int, int]) -> tuple[U8, tuple[int, int]]:
        """The mask of the window ``win`` (x0, y0, x1, y1) [region pixels] and the address
        and row stride [bytes] of its first byte: a view of the rectangle :meth:`prepare`
        made where it holds the window, else of :attr:`bw`."""
        x0, y0, x1, y1 = win
        r0, s0, r1, s1 = self._rect
        part = self._part
        mask = (part if part is not None and r0 <= x0 and s0 <= y0 and x1 <= r1 and y1 <= s1
                else self.bw)
        stride = mask.strides[0]
        return mask[y0:y1, x0:x1], (int(mask.ctypes.data) + y0 * stride + x0, stride)

    @functools.cached_property
    def _gray_at(self) -> int:
        return int(self.gray.ctypes.data)

    @functools.cached_property
    def addresses(self) -> Addresses:
        """(address, row stride [bytes]) of ``gray``'s and ``bw``'s first pixels."""
        return ((self._gray_at, int(self.gray.strides[0])),
                (int(self.bw.ctypes.data), int(self.bw.strides[0])))

    @functools.cached_property
    def outlines(self) -> tuple[list[Contour], MatLike]:
        """The mask's contours and their hierarchy (RETR_CCOMP, so a dot inside a hole of a
        dark region is still an outer contour); ``([], empty)`` without any."""
        contours, hier = cv2.findContours(self.bw, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        return (list(contours), hier[0]) if hier is not None else ([], np.empty((0, 4)))

    def blobs(self, near: F64 | None = None, within: float = math.inf) -> list[Blob]:
        """The dot-like blobs of the region; with ``near`` (n, 2) [px, whole-image pixels],
        only those whose box centre lies within ``within`` (+ 2) [px] of a finite point of
        ``near`` are refined."""
        local = None
        if near is not None:
            local = near[np.isfinite(near).all(axis=1)] - np.asarray(self.offset, np.float64)
        out: list[Blob] = []
        ox, oy = self.offset
        contours, hier = self.outlines
        for i, box in boxes_ok(contours, hier, self.bw.shape, local, within):
            got = dot(contours[i], self.bw.shape, box, False, self.gray, self.bw, (0, 0),
                       self.addresses, self.resid_rel)
            if isinstance(got, tuple):
                out.append(Blob(got[0] + ox, got[1] + oy, got[2], got[3]))
            if len(out) >= MAX_BLOBS:
                break
        return out

    def blobs_near(self, near: F64, within: float, half: float) -> list[Blob] | None:
        """:meth:`blobs` ``(near, within)`` for finite points ``near`` (n, 2) [px, whole
        image], found in the bounding rectangle of the windows of ``half`` [px] around the
        points instead of the whole region: the mask made there alone (:meth:`prepare`),
        findContours on a part of the pixels, and a few contours to sort. The same mask and
        ROI pixels, so the same blobs, bit for bit. None where the rectangle cannot tell (a
        contour cut by its edge near a point, or a blob whose ROI it clips where the region
        does not): then the caller asks :meth:`blobs`. One rectangle for all the points, so
        one threshold and one findContours a frame."""
        local = (near - np.asarray(self.offset, np.float64)).tolist()
        if not local:
            return None
        hh, ww = self.gray.shape
        x0, y0, x1, y1 = ww, hh, 0, 0
        for px, py in local:
            wx0, wy0 = max(int(px - half), 0), max(int(py - half), 0)
            wx1, wy1 = min(int(px + half) + 1, ww), min(int(py + half) + 1, hh)
            if wx1 - wx0 < 3 or wy1 - wy0 < 3:
                return None
            x0, y0, x1, y1 = min(x0, wx0), min(y0, wy0), max(x1, wx1), max(y1, wy1)
        self.prepare((x0, y0, x1, y1))
        return self._window_blobs(local, (x0, y0, x1, y1), within + 2.0)

    def _window_blobs(self, local: list[list[float]], win: tuple[int, int, int, int],
                      reach: float) -> list[Blob] | None:
        """The blobs of :meth:`blobs_near` in the window ``win`` (x0, y0, x1, y1) [region
        pixels] around the points ``local`` [region pixels]."""
        wx0, wy0, wx1, wy1 = win
        hh, ww = self.gray.shape
        sub_bw, bw_at = self.window_mask(win)
        contours, hier = cv2.findContours(sub_bw, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is None:
            return []
        out: list[Blob] = []
        sw, sh = wx1 - wx0, wy1 - wy0
        gs = self.gray.strides[0]
        for c, hi in zip(contours, hier[0].tolist(), strict=True):
            if hi[3] != -1 or len(c) < 8:
                continue
            x, y, w, h = cv2.boundingRect(c)
            cut = ((x == 0 and wx0 > 0) or (y == 0 and wy0 > 0)
                   or (x + w == sw and wx1 < ww) or (y + h == sh and wy1 < hh))
            if cut:  # a dot-like blob holds its centre: is that within reach of a point?
                if any(x + wx0 - reach <= px <= x + w - 1 + wx0 + reach
                       and y + wy0 - reach <= py <= y + h - 1 + wy0 + reach
                       for px, py in local):
                    return None
                continue
            box = (x + wx0, y + wy0, w, h)
            if not box_ok(box, (hh, ww), local, reach):
                continue
            got = dot(c, (hh, ww), (x, y, w, h), roi(box, (0, 0, ww, hh)) != roi(box, win),
                       self.gray[wy0:wy1, wx0:wx1], sub_bw, (wx0, wy0),
                       ((self._gray_at + wy0 * gs + wx0, gs), bw_at), self.resid_rel)
            if got is CLIPPED:
                return None  # the window clips this blob's ROI where the region does not
            if isinstance(got, tuple):
                out.append(Blob(got[0] + self.offset[0], got[1] + self.offset[1], got[2],
                                got[3]))
        return out


def threshold(gray: U8, offset: tuple[int, int] = (0, 0), block: int = 81,
              resid_rel: float = 0.0) -> Region | None:
    """The :class:`Region` of ``gray`` (top-left pixel ``offset``), locally thresholded by
    :func:`binarize`; None for an empty one. (A region with less than
    :data:`replay.stack.tracking.dots.MIN_CONTRAST` between its extremes has no blob: the
    contrast test of :func:`replay.stack.tracking.dots.dot` rejects every one.)"""
    if gray.size == 0:
        return None
    return Region(gray, offset, block, resid_rel)


def detect(gray: U8, offset: tuple[int, int] = (0, 0), near: F64 | None = None,
           within: float = math.inf, block: int = 81, resid_rel: float = 0.0) -> list[Blob]:
    """Every dot-like blob of ``gray`` (a region whose top-left pixel is ``offset``): the
    blobs of its :func:`threshold` region (see :meth:`Region.blobs` for ``near``)."""
    region = threshold(gray, offset, block, resid_rel)
    return [] if region is None else region.blobs(near, within)


class BlobTracker(Tracker):
    """Dot tracker; see the module docstring. ``window_px`` = search radius [px];
    ``residual``: the shape test's ellipse-residual limit, ``"absolute"``
    (:data:`~replay.stack.tracking.dots.MAX_ELLIPSE_RESID`) or ``"relative"`` (that, or
    :data:`~replay.stack.tracking.dots.RESID_PER_RADIUS` times the dot's equivalent radius
    where larger: large dots under pixel noise)."""

    name = "blobs"
    image_only = True  # nothing kept between calls (the kernel's scratch is zeroed at each)

    def __init__(self, width: int, height: int, window_px: float = 60.0,
                 polarity: str = "dark", residual: str = "absolute") -> None:
        if polarity not in ("dark", "light"):
            raise ValueError(f"blob polarity {polarity!r}: expected 'dark' or 'light'")
        if residual not in ("absolute", "relative"):
            raise ValueError(f"blob residual {residual!r}: expected 'absolute' or 'relative'")
        self.width, self.height, self.window_px = int(width), int(height), float(window_px)
        self.polarity, self.residual = polarity, residual
        self.resid_rel = RESID_PER_RADIUS if residual == "relative" else 0.0
        self.cx, self.cy = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        self._centre = np.array([self.cx, self.cy])  # read only
        self._nan = np.full(2 * N_POINTS, np.nan)  # read only (finish copies it)
        #: local-threshold block [px]: 1/8 of the width (two diameters of the largest dot)
        self.block = max(15, self.width // 8)

    def track(self, obs: Observation, predicted: F64 | None) -> TrackResult:
        """Track the 4 dots in ``obs.image``; ``predicted`` (8,) [px, paper frame] or None."""
        t0, c0 = time.perf_counter(), time.process_time()
        nan = self._nan
        image = obs.image
        if not isinstance(image, np.ndarray) or not valid_image(image, self.width, self.height):
            return finish(nan, [False] * N_POINTS, t0, c0, status="bad_image",
                          reason=image_fault(image, self.width, self.height))
        if self.polarity == "light":  # light dots on a dark board: invert, then as dark
            g = gray_of(image, self.width, self.height)
            image = np.asarray(255 - g, dtype=np.uint8) if g is not None else image
        pred = self._pred_px(predicted)
        if pred is None:
            found = self._acquire(gray_of(image, self.width, self.height))
            if found is None:
                return finish(nan, [False] * N_POINTS, t0, c0, reason="no 4 dots found")
            return finish(self._paper(found), [True] * N_POINTS, t0, c0)
        pts, valid = self._detect_near(image, pred)
        if not all(valid):
            # re-acquire on the whole image (the prediction drifted, e.g. the robot did not
            # follow the open-loop inputs) and keep the dots in the prediction's order
            found = self._acquire(gray_of(image, self.width, self.height))
            if found is not None:
                return finish(self._paper(match_order(found, pred)), [True] * N_POINTS, t0, c0)
        return finish(self._paper(pts), valid, t0, c0)

    def _acquire(self, gray: U8 | None) -> F64 | None:
        """The 4 dots of the whole frame ``gray`` (:func:`acquire`), or None."""
        if gray is None:
            return None
        return acquire(detect(gray, block=self.block, resid_rel=self.resid_rel))

    def _pred_px(self, predicted: F64 | None) -> F64 | None:
        """Predicted points (4, 2) in OpenCV pixels, or None if absent / all non-finite."""
        if predicted is None:
            return None
        p = np.asarray(predicted, dtype=np.float64).reshape(-1)
        if p.size != 2 * N_POINTS or not np.isfinite(p).any():
            return None
        return np.asarray(p.reshape(N_POINTS, 2) + self._centre, np.float64)

    def _detect_near(self, image: U8, pred: F64) -> tuple[F64, list[bool]]:
        """The predicted points' dots in the bounding box of the finite predicted points +
        window + radius: first among the blobs within ``NEAR_PX`` of a prediction (a
        replay's prediction is mostly within a pixel: the other blobs of the region are
        then never refined), else among those within ``window_px``."""
        fin = [(u, v) for u, v in pred.tolist() if math.isfinite(u) and math.isfinite(v)]
        m = self.window_px + MAX_RADIUS
        us, vs = [u for u, _ in fin], [v for _, v in fin]
        x0, y0 = max(math.floor(min(us) - m), 0), max(math.floor(min(vs) - m), 0)
        x1 = min(math.ceil(max(us) + m), self.width)
        y1 = min(math.ceil(max(vs) + m), self.height)
        if x1 - x0 < 3 or y1 - y0 < 3:
            return _lost()
        crop = image[y0:y1, x0:x1]
        if crop.ndim == 3 and crop.shape[2] == 3:
            gray = np.asarray(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
        else:  # a view: OpenCV reads ROIs in place (BORDER_ISOLATED: nothing outside)
            gray = crop if crop.ndim == 2 else crop[:, :, 0]
        region = threshold(gray, (x0, y0), block=self.block, resid_rel=self.resid_rel)
        if region is None:
            return _lost()
        window = min(NEAR_PX, self.window_px)
        blobs = None
        if len(fin) == N_POINTS:  # each point's window holds a dot of radius <= r [px]
            gap = min(math.dist(a, b) for i, a in enumerate(fin) for b in fin[i + 1:])
            r = DOT_SPACING_RATIO * gap
            blobs = region.blobs_near(pred, window, window + 2.0 + 1.4 * r + 6.0)
        pts, valid = assign(pred, region.blobs(pred, window) if blobs is None else blobs, window)
        if all(valid) or window >= self.window_px:
            return pts, valid
        return assign(pred, region.blobs(pred, self.window_px), self.window_px)

    def _paper(self, pts: F64) -> F64:
        """(4, 2) OpenCV pixels -> (8,) paper frame [px]."""
        return np.asarray(pts - self._centre, dtype=np.float64).reshape(-1)


def _lost() -> tuple[F64, list[bool]]:
    """No point found: NaN features, every point invalid."""
    return np.full((N_POINTS, 2), np.nan), [False] * N_POINTS


def build(options: TrackerOptions) -> BlobTracker:
    """The ``blobs`` tracker for the image size and the dots' polarity."""
    return BlobTracker(options.width, options.height, polarity=options.polarity,
                       residual=options.blob_residual)
