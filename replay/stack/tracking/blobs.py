"""The dot tracker: 4 black filled circles on a light board (``polarity="dark"``, the
default), or 4 light circles on a dark board (``polarity="light"``: the frame's grey
levels are inverted first, then everything below applies unchanged).

Per call: grayscale, Otsu threshold (dark blobs are foreground), connected components,
a shape filter (area, bounding-box aspect, fill, contour circularity), then a sub-pixel
centre per blob from the intensity moments of a small ROI around it (weights
``plane - I`` over the blob dilated by a few px, ``plane`` = the board's level fitted to the
ROI border), and a contrast/cleanliness check that rejects noise-made blobs.

With a prediction, only the bounding box of the predicted points expanded by
``window_px`` + ``MAX_RADIUS`` is thresholded; the blobs within ``NEAR_PX`` of a predicted
point are refined first, and only when they do not give every point its dot, those
within ``window_px`` (a replay's prediction is mostly within a pixel). The first search
looks for contours only in a window around each point (:meth:`Region.blobs_near`, the
same blobs bit for bit, else the whole region), and the per-blob centre and ellipse
residual are computed by ``blob_kernel.c`` where a C compiler is found (the same bits as
numpy: :mod:`replay.stack.tracking.native`). Issue 11: 0.87 ms a frame to about 0.5 ms
at 640x480 on the paper log. The points take their blobs as :func:`assign` says,
in the prediction's order. Without a prediction (first frame, reacquisition) the whole
image is searched, the most dot-like blobs are combined 4 at a time, the consistent
combination (similar radii, well separated, convex) of largest total area wins, and its
points are ordered to match the layout of s*: the two with the smallest v are the top
pair, and each pair is sorted by u, giving TL, TR, BL, BR. That ordering assumes the
target's in-image rotation is below 45 deg.

Blobs touching the processed region's border (a dot leaving the image) are rejected, so a
dot cut by the image border is an invalid point, never a biased one.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
from cv2.typing import MatLike
from numpy.typing import NDArray

from replay.stack.tracking.base import Tracker, TrackerOptions
from replay.stack.tracking.native import BlobKernel, blob_kernel
from replay.types import F64, Observation, TrackResult

U8 = NDArray[np.uint8]
Addresses = tuple[tuple[int, int], tuple[int, int]]  # (address, row stride [bytes]) x 2
Contour = MatLike  # (m, 1, 2) int32 from cv2.findContours
N_POINTS = 4
MIN_AREA = 12.0  # smallest dot [px^2] (radius ~2 px)
MAX_RADIUS = 40.0  # largest dot radius searched around a prediction [px]
NEAR_PX = 12.0  # first search radius around a prediction [px] (then window_px)
DOT_SPACING_RATIO = 0.20  # dot radius / smallest dot spacing the near windows hold [-]
MIN_CIRCULARITY = 0.78  # 4 pi A / P^2 (small digitised discs reach 0.83; squares 0.70-0.87)
MAX_ELLIPSE_RESID = 0.9  # contour vs moment ellipse [px] (discs <= 0.6, squares >= 1.1)
MIN_CONTRAST = 40.0  # board minus dot [grey levels]
MAX_BG_SPREAD = 0.35  # robust std of the ROI border / contrast [-] (shaded boards reach 0.3)
MIN_FILL, MAX_FILL = 0.55, 0.86  # contour area / its bbox (disc 0.785, tilted ellipse > 0.6)
MAX_FILL_SMALL = 0.95  # the same below 200 px^2, where digitisation spreads discs to 0.7-0.94
LOCAL_OFFSET = 25  # a dot is this much darker than its neighbourhood mean [grey levels]
MAX_RADIUS_RATIO = 1.6  # largest / smallest dot radius in one acquisition [-]
MAX_BLOBS = 64  # blobs refined per call, at most
ACQUIRE_CANDIDATES = 8  # blobs combined 4 at a time when acquiring
MAX_LAYOUT_RESID = 0.15  # affine fit of s* to an acquired quadruple, relative [-]
DESIRED_LAYOUT = np.array([[-61.0, -38.0], [60.0, -38.0], [-56.0, 95.0], [62.0, 92.0]])  # s*


@dataclass(frozen=True)
class Blob:
    """One dot candidate in OpenCV pixel coordinates of the whole image."""

    x: float  # sub-pixel centre, column [px]
    y: float  # sub-pixel centre, row [px]
    area: float  # component area [px^2]
    circularity: float  # 4 pi A / P^2 [-]

    @property
    def radius(self) -> float:
        """Equivalent-disc radius [px]."""
        return math.sqrt(self.area / math.pi)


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


def _partition_median(a: NDArray[np.float64] | NDArray[np.uint8]) -> float:
    """Median (upper) of a 1-D array, cheaper than np.median for small arrays."""
    k = a.size // 2
    return float(np.partition(a, k)[k])


def _shape(c: Contour, perimeter: float | None = None) -> tuple[float, float, float]:
    """Pixel area [px^2], circularity 4 pi A / P^2 [-] and ellipse residual [px] of contour c.

    The contour runs through boundary pixel centres; offsetting it by half a pixel gives
    A = area + P/2 + pi/4 and P = P + pi. The residual is the largest deviation of the
    contour from its polygon's moment ellipse, scaled to the equivalent radius [px]:
    digitised discs and ellipses stay below ~0.6 px, squares of side >= 8 px exceed 1 px.
    ``perimeter``: ``cv2.arcLength(c, True)`` where the caller has it.
    """
    m = cv2.moments(c)
    p = float(cv2.arcLength(c, True)) if perimeter is None else perimeter
    area = m["m00"] + p / 2.0 + math.pi / 4.0
    if m["m00"] <= 1.0:
        return area, 0.0, math.inf
    circ = 4.0 * math.pi * area / (p + math.pi) ** 2
    c00, c01, c11 = m["mu20"] / m["m00"], m["mu11"] / m["m00"], m["mu02"] / m["m00"]
    det = c00 * c11 - c01 * c01
    if det <= 1e-9:
        return area, circ, math.inf
    kernel = blob_kernel()
    mx, my = m["m10"] / m["m00"], m["m01"] / m["m00"]
    if kernel is not None and c.dtype == np.int32 and c.flags.c_contiguous:
        resid = kernel.ellipse_resid(c, mx, my, c00, c01, c11, det, m["m00"])
        return area, float(circ), resid
    xy = c.reshape(-1, 2).astype(np.float64)
    dx, dy = xy[:, 0] - mx, xy[:, 1] - my
    rho = np.sqrt((c11 * dx * dx - 2.0 * c01 * dx * dy + c00 * dy * dy) / det) / 2.0
    resid = float(np.abs(rho - _partition_median(rho)).max()) * math.sqrt(m["m00"] / math.pi)
    return area, float(circ), resid


def _border(roi: NDArray[np.uint8]) -> F64:
    """The ROI's border pixels [grey] in the order of :func:`_border_design` (top, bottom,
    left, right)."""
    return np.concatenate([roi[0], roi[-1], roi[1:-1, 0], roi[1:-1, -1]]).astype(np.float64)


def _contrast_ok(roi: NDArray[np.uint8], border: F64, own: NDArray[np.bool_]
                 ) -> tuple[float, float] | None:
    """Background level of ``roi`` (the median of its ``border``) and its robust spread
    [grey] if the blob ``own`` is dark, clean and contrasted enough."""
    bg = _partition_median(border)
    spread = 1.4826 * _partition_median(np.abs(border - bg))
    contrast = bg - float(_partition_median(roi[own]))
    if contrast < MIN_CONTRAST or spread > MAX_BG_SPREAD * contrast:
        return None
    return bg, spread


def _background_plane(shape: tuple[int, int], border: F64, bg: float, spread: float
                      ) -> tuple[float, float, float]:
    """The board's grey level under the blob [grey] as a plane ``(a, b, d)``: a + b col + d
    row [ROI pixels], fitted to the ROI ``border`` by least squares (a shaded board has a
    gradient; a single level biases the weighted centroid towards its darker side: 1.2 px
    RMS on the rendered s*, 0.12 px with the plane). Border pixels further than
    ``max(4, 3 spread)`` from ``bg`` (another blob on the border) are left out; the level
    ``bg`` where the fit is not determined (fewer than 8 pixels kept)."""
    design, inv = _border_design(*shape)
    keep = np.abs(border - bg) <= max(4.0, 3.0 * spread)
    if border.size >= 8 and keep.all():  # the common case: the whole border, cached
        return _plane(design, inv, border)
    x = design[keep]
    ata = x.T @ x
    if x.shape[0] < 8 or abs(float(np.linalg.det(ata))) < 1e-9:
        return bg, 0.0, 0.0
    a, b, d = np.linalg.solve(ata, x.T @ border[keep])
    return float(a), float(b), float(d)


def _plane(design: F64, inv: F64, border: F64) -> tuple[float, float, float]:
    """``inv @ (design.T @ border)`` (:func:`_border_design`), written out in the order
    ``blob_kernel.c`` computes it (the sums are integers, so exact in any order)."""
    s0, s1, s2 = (design.T @ border).tolist()
    (i0, i1, i2), (i3, i4, i5), (i6, i7, i8) = inv.tolist()
    return i0 * s0 + i1 * s1 + i2 * s2, i3 * s0 + i4 * s1 + i5 * s2, i6 * s0 + i7 * s1 + i8 * s2


@functools.lru_cache(maxsize=256)
def _border_design(hh: int, ww: int) -> tuple[F64, F64]:
    """The least-squares design ``[1, col, row]`` (n, 3) of the border pixels of an (hh, ww)
    ROI in the order of :func:`_border` (top, bottom, left, right), and the inverse of its
    normal matrix (read only: cached)."""
    c_all, r_in = np.arange(ww, dtype=np.float64), np.arange(1, hh - 1, dtype=np.float64)
    cc = np.concatenate([c_all, c_all, np.zeros(hh - 2), np.full(hh - 2, ww - 1.0)])
    rr = np.concatenate([np.zeros(ww), np.full(ww, hh - 1.0), r_in, r_in])
    design = np.column_stack([np.ones(cc.size), cc, rr])
    inv = np.linalg.inv(design.T @ design)
    design.flags.writeable = False
    inv.flags.writeable = False
    return design, inv


@functools.lru_cache(maxsize=256)
def _inverse_address(hh: int, ww: int) -> tuple[F64, int]:
    """The inverse normal matrix of :func:`_border_design` and its address (kept together,
    so the address stays valid while it is cached)."""
    inv = _border_design(hh, ww)[1]
    return inv, int(inv.ctypes.data)


@functools.lru_cache(maxsize=1024)
def _disc(hh: int, ww: int, cx2: int, cy2: int, rad2: int) -> NDArray[np.bool_]:
    """The pixels of an (hh, ww) ROI within ``rad2 / 2`` of (``cx2 / 2``, ``cy2 / 2``)
    [ROI pixels] (halves, so the key is integer; read only: it is cached)."""
    dc = np.arange(ww, dtype=np.float64) - cx2 / 2.0
    dr = np.arange(hh, dtype=np.float64) - cy2 / 2.0
    rad = rad2 / 2.0
    disc = (dc * dc)[None, :] + (dr * dr)[:, None] <= rad * rad
    disc.flags.writeable = False
    return disc


def _pad(box: tuple[int, int, int, int]) -> int:
    """How far :func:`_refine`'s ROI reaches beyond a blob's bounding box [px]."""
    return 3 + max(box[2], box[3]) // 5


def _roi(box: tuple[int, int, int, int], bounds: tuple[int, int, int, int]
         ) -> tuple[int, int, int, int]:
    """:func:`_refine`'s ROI (x0, y0, x1, y1) around the bounding box ``box`` (x, y, w, h):
    the box grown by :func:`_pad`, clipped to ``bounds`` (x0, y0, x1, y1) [px]."""
    x, y, w, h = box
    pad = _pad(box)
    return (max(x - pad, bounds[0]), max(y - pad, bounds[1]), min(x + w + pad, bounds[2]),
            min(y + h + pad, bounds[3]))


def _refine(gray: U8, bw: U8, c: Contour, box: tuple[int, int, int, int],
            origin: tuple[int, int] = (0, 0), addr: Addresses | None = None
            ) -> tuple[float, float] | None:
    """Sub-pixel centre (col, row) [px, region pixels + ``origin``] of the dark blob bounded
    by ``c``.

    Weights ``plane - I`` (not clipped, so noise averages out; the plane of
    :func:`_background_plane`) over a disc of radius (half the bbox size + pad) around the
    blob, minus other dark blobs' pixels. The weighted sums come from two
    ``cv2.moments`` of the mask and of the masked image: with the plane a + b c + d r,
    sum(w) = a M00 + b M10 + d M01 - I00 and likewise for the first moments. None if the
    blob fails the contrast check of :func:`_contrast_ok`. With ``addr`` (the addresses
    and row strides of ``gray``'s and ``bw``'s first pixels) and the compiled kernel, the
    kernel computes it.
    """
    x, y, w, h = box
    pad = _pad(box)
    hh, ww = gray.shape
    x0, y0, x1, y1 = _roi(box, (0, 0, ww, hh))
    roi = gray[y0:y1, x0:x1]
    disc_key = (2 * (x - x0) + w - 1, 2 * (y - y0) + h - 1, max(w, h) + 2 * pad - 2)
    kernel = blob_kernel()
    if kernel is not None and addr is not None:  # the same bits as below (native.py)
        if kernel.fill(c, (x0, y0), *roi.shape) is None:  # drawContours' pixels (native.py)
            cv2.drawContours(kernel.scratch(*roi.shape), [c], -1, 1, -1, offset=(-x0, -y0))
        (ga, gs), (ba, bs) = addr
        code, col, row = kernel.refine((ga + y0 * gs + x0, gs), (ba + y0 * bs + x0, bs),
                                       roi.shape, (x - x0, y - y0, w, h),
                                       _inverse_address(y1 - y0, x1 - x0)[1], disc_key,
                                       (x0 + origin[0], y0 + origin[1]), MIN_CONTRAST,
                                       MAX_BG_SPREAD)
        if code >= 0:
            return (col, row) if code == 1 else None
    own_u8 = np.zeros(roi.shape, dtype=np.uint8)
    cv2.drawContours(own_u8, [c], -1, 1, -1, offset=(-x0, -y0))
    own = own_u8.view(np.bool_)
    border = _border(roi)
    found = _contrast_ok(roi, border, own)
    if found is None:
        return None
    a, b, d = _background_plane(roi.shape, border, *found)
    disc = _disc(y1 - y0, x1 - x0, *disc_key)  # radius max(w, h) / 2 + pad - 1
    mask = bw[y0:y1, x0:x1] == 0
    mask |= own
    mask &= disc
    mu8 = mask.view(np.uint8)
    g = cv2.moments(mu8)  # 0/1 already (binaryImage=True is slower)
    i = cv2.moments(roi * mu8)
    total = a * g["m00"] + b * g["m10"] + d * g["m01"] - i["m00"]
    if total <= 0.0:
        return None
    sx = a * g["m10"] + b * g["m20"] + d * g["m11"] - i["m10"]
    sy = a * g["m01"] + b * g["m11"] + d * g["m02"] - i["m01"]
    return (x0 + origin[0]) + sx / total, (y0 + origin[1]) + sy / total


CLIPPED = object()  # _dot: the window clips the blob's ROI (the window cannot tell)


def _dot(c: Contour, shape: tuple[int, int], box: tuple[int, int, int, int], clipped: bool,
         gray: U8, bw: U8, origin: tuple[int, int], addr: Addresses
         ) -> tuple[float, float, float, float] | object | None:
    """The dot of contour ``c`` (bounding box ``box`` in ``gray``'s and ``bw``'s pixels, in a
    region of ``shape``): (column, row [px, + ``origin``], area [px^2], circularity) by
    :func:`_candidate` and :func:`_refine`; None if it is not one (or fails the contrast
    check), :data:`CLIPPED` for a dot whose ROI ``clipped`` says a window cuts. With the
    compiled kernel, one call does both (``blob_candidate``: the same bits)."""
    kernel = _shape_kernel()
    if kernel is None or c.dtype != np.int32:
        cand = _candidate(c, shape, box)
        if cand is None:
            return None
        if clipped:
            return CLIPPED
        xy = _refine(gray, bw, c, box, origin, addr)
        return None if xy is None else (xy[0], xy[1], cand[0], cand[1])
    x, y, w, h = box
    hh, ww = gray.shape
    x0, y0, x1, y1 = _roi(box, (0, 0, ww, hh))
    pad = _pad(box)
    (ga, gs), (ba, bs) = addr
    params = (w, h, int(clipped), ga + y0 * gs + x0, gs, ba + y0 * bs + x0, bs, y1 - y0,
              x1 - x0, x - x0, y - y0, _inverse_address(y1 - y0, x1 - x0)[1],
              2 * (x - x0) + w - 1, 2 * (y - y0) + h - 1, max(w, h) + 2 * pad - 2, x0, y0,
              x0 + origin[0], y0 + origin[1])
    code, area, circ, col, row = kernel.candidate(c, 0.05 * shape[0] * shape[1], params)
    if code == 1:
        return col, row, area, circ
    if code == -2:
        return CLIPPED
    if code in (0, 2):
        return None
    xy = _refine(gray, bw, c, box, origin, addr)  # the numpy refine, or drawContours
    return None if xy is None else (xy[0], xy[1], area, circ)


def _boxes_ok(contours: list[Contour], hier: MatLike, shape: tuple[int, int],
              near: F64 | None, within: float) -> list[tuple[int, tuple[int, int, int, int]]]:
    """(index, bounding box) of the outer contours (of 8 points or more) whose box passes
    :func:`_box_ok`, with ``near`` (n, 2) [px, region pixels] or None (no distance test)."""
    pts = None if near is None else near.tolist()
    out = []
    for i, (c, hi) in enumerate(zip(contours, hier.tolist(), strict=True)):
        if hi[3] == -1 and len(c) >= 8:
            x, y, w, h = cv2.boundingRect(c)
            box = (x, y, w, h)
            if _box_ok(box, shape, pts, within + 2.0):
                out.append((i, box))
    return out


def _box_ok(box: tuple[int, int, int, int], shape: tuple[int, int],
            near: list[list[float]] | None, reach: float) -> bool:
    """Can the bounding box ``box`` [region pixels] hold a whole dot: not touching the
    region's border (maybe cut), not too elongated, within the area bounds, and (with
    ``near``) its centre within ``reach`` [px] of a point of ``near``."""
    x, y, w, h = box
    if not (x > 0 and y > 0 and x + w < shape[1] and y + h < shape[0]):
        return False
    if min(w, h) < 0.35 * max(w, h) or not MIN_AREA <= w * h <= 0.08 * shape[0] * shape[1]:
        return False  # area <= w h (disc ~0.79)
    if near is None:
        return True
    cx, cy = x + (w - 1) / 2.0, y + (h - 1) / 2.0
    return any((qx - cx) ** 2 + (qy - cy) ** 2 <= reach * reach for qx, qy in near)


def _shape_kernel() -> BlobKernel | None:
    """The compiled kernel with :func:`_candidate`'s thresholds set, or None."""
    kernel = blob_kernel()
    if kernel is not None and not kernel.limits_set:
        kernel.set_limits((MIN_AREA, 0.0, MIN_FILL, MAX_FILL, MAX_FILL_SMALL, MIN_CIRCULARITY,
                           MAX_ELLIPSE_RESID, MIN_CONTRAST, MAX_BG_SPREAD))
    return kernel


def _candidate(c: Contour, shape: tuple[int, int], box: tuple[int, int, int, int]
               ) -> tuple[float, float] | None:
    """(area [px^2], circularity) if contour ``c`` (its bounding box ``box`` passed
    :func:`_box_ok`) looks like a whole dot."""
    w, h = box[2], box[3]
    kernel = _shape_kernel()
    if kernel is not None and c.dtype == np.int32:  # the same bits as below (native.py)
        return kernel.shape(c, w, h, 0.05 * shape[0] * shape[1])
    # the cheap tests of _shape's quantities first (C calls only), then the ellipse fit
    a0 = float(cv2.contourArea(c))
    per = float(cv2.arcLength(c, True))
    area = a0 + per / 2.0 + math.pi / 4.0
    if not MIN_AREA <= area <= 0.05 * shape[0] * shape[1]:
        return None
    fill = a0 / max((w - 1) * (h - 1), 1)
    max_fill = MAX_FILL if area >= 200.0 else MAX_FILL_SMALL
    if not MIN_FILL <= fill <= max_fill:
        return None  # squares: ~1 axis-aligned (blurred ~0.88), discs 0.73-0.85
    if 4.0 * math.pi * area / (per + math.pi) ** 2 < MIN_CIRCULARITY:
        return None
    area, circ, resid = _shape(c, per)
    if circ < MIN_CIRCULARITY or resid > MAX_ELLIPSE_RESID:
        return None
    return area, circ


def binarize(gray: U8, block: int) -> U8:
    """Dark-on-light mask: a pixel is "dark" when it is ``LOCAL_OFFSET`` grey levels below
    the mean of its ``block`` x ``block`` neighbourhood. A local threshold, because a
    rendered or real board is shaded (a global Otsu level merges the dots on its darker
    half with the board)."""
    blk = max(3, block | 1)
    kernel = blob_kernel()
    dark = kernel.adaptive_dark(gray, blk, LOCAL_OFFSET) if kernel is not None else None
    if dark is not None:  # cv2.adaptiveThreshold's pixels (blob_kernel.c)
        return np.asarray(dark, np.uint8)
    return np.asarray(cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C,
                                            cv2.THRESH_BINARY_INV, blk, LOCAL_OFFSET), np.uint8)


@dataclass(frozen=True)
class Region:
    """A thresholded region of a frame: its grey levels, the dark mask of :func:`binarize`
    and its top-left pixel in the whole image; its contours are found when first asked."""

    gray: U8
    bw: U8
    offset: tuple[int, int]

    @functools.cached_property
    def addresses(self) -> Addresses:
        """(address, row stride [bytes]) of ``gray``'s and ``bw``'s first pixels."""
        return ((int(self.gray.ctypes.data), int(self.gray.strides[0])),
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
        for i, box in _boxes_ok(contours, hier, self.bw.shape, local, within):
            got = _dot(contours[i], self.bw.shape, box, False, self.gray, self.bw, (0, 0),
                       self.addresses)
            if isinstance(got, tuple):
                out.append(Blob(got[0] + ox, got[1] + oy, got[2], got[3]))
            if len(out) >= MAX_BLOBS:
                break
        return out

    def blobs_near(self, near: F64, within: float, half: float) -> list[Blob] | None:
        """:meth:`blobs` ``(near, within)`` for finite points ``near`` (n, 2) [px, whole
        image], found in a window of ``half`` [px] around each point instead of the whole
        region: findContours on a quarter of the pixels, and a few contours to sort. The
        same mask and ROI pixels, so the same blobs, bit for bit. None where a window cannot
        tell (a contour cut by its inner edge near its point, or a blob whose ROI it clips
        where the region does not): then the caller asks :meth:`blobs`."""
        local = (near - np.asarray(self.offset, np.float64)).tolist()
        hh, ww = self.bw.shape
        reach = within + 2.0
        seen: set[tuple[int, int, int, int]] = set()
        out: list[Blob] = []
        for px, py in local:
            wx0, wy0 = max(int(px - half), 0), max(int(py - half), 0)
            wx1, wy1 = min(int(px + half) + 1, ww), min(int(py + half) + 1, hh)
            if wx1 - wx0 < 3 or wy1 - wy0 < 3:
                return None
            found = self._window_blobs(local, (wx0, wy0, wx1, wy1), (px, py), reach, seen)
            if found is None:
                return None
            out.extend(found)
        return out

    def _window_blobs(self, local: list[list[float]], win: tuple[int, int, int, int],
                      point: tuple[float, float], reach: float,
                      seen: set[tuple[int, int, int, int]]) -> list[Blob] | None:
        """The blobs of :meth:`blobs_near` in one window ``win`` (x0, y0, x1, y1) [region
        pixels] around ``point``; boxes in ``seen`` (found in an earlier window) skipped."""
        wx0, wy0, wx1, wy1 = win
        hh, ww = self.bw.shape
        sub_bw = self.bw[wy0:wy1, wx0:wx1]
        contours, hier = cv2.findContours(sub_bw, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
        if hier is None:
            return []
        out: list[Blob] = []
        sw, sh = wx1 - wx0, wy1 - wy0
        for c, hi in zip(contours, hier[0].tolist(), strict=True):
            if hi[3] != -1 or len(c) < 8:
                continue
            x, y, w, h = cv2.boundingRect(c)
            cut = ((x == 0 and wx0 > 0) or (y == 0 and wy0 > 0)
                   or (x + w == sw and wx1 < ww) or (y + h == sh and wy1 < hh))
            if cut:  # a dot-like blob holds its centre: is that within reach of the point?
                if (x + wx0 - reach <= point[0] <= x + w - 1 + wx0 + reach
                        and y + wy0 - reach <= point[1] <= y + h - 1 + wy0 + reach):
                    return None
                continue
            box = (x + wx0, y + wy0, w, h)
            if box in seen or not _box_ok(box, (hh, ww), local, reach):
                continue
            seen.add(box)
            (ga, gs), (ba, bs) = self.addresses
            got = _dot(c, (hh, ww), (x, y, w, h), _roi(box, (0, 0, ww, hh)) != _roi(box, win),
                       self.gray[wy0:wy1, wx0:wx1], sub_bw, (wx0, wy0),
                       ((ga + wy0 * gs + wx0, gs), (ba + wy0 * bs + wx0, bs)))
            if got is CLIPPED:
                return None  # the window clips this blob's ROI where the region does not
            if isinstance(got, tuple):
                out.append(Blob(got[0] + self.offset[0], got[1] + self.offset[1], got[2],
                                got[3]))
        return out


def threshold(gray: U8, offset: tuple[int, int] = (0, 0), block: int = 81) -> Region | None:
    """The :class:`Region` of ``gray`` (top-left pixel ``offset``), locally thresholded by
    :func:`binarize`; None for an empty one. (A region with less than ``MIN_CONTRAST``
    between its extremes has no blob: :func:`_contrast_ok` rejects every one.)"""
    if gray.size == 0:
        return None
    return Region(gray, binarize(gray, block), offset)


def detect(gray: U8, offset: tuple[int, int] = (0, 0), near: F64 | None = None,
           within: float = math.inf, block: int = 81) -> list[Blob]:
    """Every dot-like blob of ``gray`` (a region whose top-left pixel is ``offset``): the
    blobs of its :func:`threshold` region (see :meth:`Region.blobs` for ``near``)."""
    region = threshold(gray, offset, block)
    return [] if region is None else region.blobs(near, within)


def assign(pred_px: F64, blobs: list[Blob], window_px: float) -> tuple[F64, list[bool]]:
    """Blobs for the predicted points (n, 2) [px], each within ``window_px`` of its point.

    With all points predicted and at least n blobs, the n blobs and their order are the
    ones whose shape fits the prediction best once the common offset is removed (the
    prediction of an open-loop interval is mostly shifted, and a nearest-blob rule then
    swaps neighbours). Otherwise each point takes its nearest unused blob.
    """
    n = len(pred_px)
    out = np.full((n, 2), np.nan)
    valid = [False] * n
    if not blobs:
        return out, valid
    if len(blobs) == n >= 2:  # the common case, in floats: what match_order does first
        pred = pred_px.tolist()
        if all(math.isfinite(u) and math.isfinite(v) for u, v in pred):
            found = [(b.x, b.y) for b in blobs]
            order = _order_of(found, pred)
            if order is not None:
                for i, (j, (px, py)) in enumerate(zip(order, pred, strict=True)):
                    qx, qy = found[j]
                    if math.sqrt((qx - px) * (qx - px) + (qy - py) * (qy - py)) <= window_px:
                        out[i], valid[i] = (qx, qy), True
                return out, valid
    xy = np.array([[b.x, b.y] for b in blobs])
    if np.isfinite(pred_px).all() and len(xy) >= 2:
        idx, q = match_subset(xy, pred_px)
        pred = pred_px.tolist()
        for i, qi in zip(idx, q.tolist(), strict=True):
            dx, dy = qi[0] - pred[i][0], qi[1] - pred[i][1]
            if math.sqrt(dx * dx + dy * dy) <= window_px:
                out[i], valid[i] = qi, True
        return out, valid
    d = np.linalg.norm(pred_px[:, None, :] - xy[None, :, :], axis=2)
    d[~np.isfinite(d)] = np.inf
    used: set[int] = set()
    for flat in np.argsort(d, axis=None, kind="stable"):
        i, j = divmod(int(flat), len(blobs))
        if d[i, j] > window_px:
            break
        if valid[i] or j in used:
            continue
        out[i], valid[i] = xy[j], True
        used.add(j)
    return out, valid


@functools.lru_cache(maxsize=16)
def _orderings(m: int, n: int) -> NDArray[np.intp]:
    """Every ordered choice of n of m indices, ``(count, n)``."""
    return np.array(list(itertools.permutations(range(m), n)), dtype=np.intp).reshape(-1, n)


def match_order(found: F64, pred_px: F64) -> F64:
    """The n of the ``found`` points (m >= n, (m, 2) [px]) and their order that fit the
    predicted points (n, 2) best: least squares after removing the mean offset, plus a
    small penalty on the offset itself. The point order survives any rotation.
    (Vectorised over every ordered choice of the 8 candidates nearest the prediction.)"""
    fin = np.isfinite(pred_px).all(axis=1)
    n = len(pred_px)
    if len(found) == n and fin.all():
        obvious = _obvious_order(found, pred_px)
        if obvious is not None:
            return obvious
    mid = pred_px.mean(axis=0) if fin.all() else np.nanmean(pred_px, axis=0)
    off = found - mid
    cand = found[np.argsort((off * off).sum(axis=1))][:8]
    orders = _orderings(len(cand), n)
    q = cand[orders]  # (count, n, 2)
    diff = q[:, fin] - pred_px[fin]
    shift = diff.mean(axis=1, keepdims=True)
    cost = ((diff - shift) ** 2).sum(axis=(1, 2)) + 0.1 * (shift**2).sum(axis=(1, 2))
    return np.asarray(q[int(np.argmin(cost))], dtype=np.float64)


def _obvious_order(found: F64, pred_px: F64) -> F64 | None:
    """The order :func:`match_order` finds, without trying every order, when n points were
    found and each is closest to its own predicted point, by less than D = the largest
    such distance, with the cost of that order below (S - 2 D)^2 / 2 (S: the smallest
    spacing of the predictions). Any other order then costs at least that much: it sends
    a point i to another's dot, so its offset differs from a fixed point's (or, with no
    fixed point, from the mean offset) by at least S - 2 D. None if this does not hold."""
    order = _order_of(found.tolist(), pred_px.tolist())
    return None if order is None else np.asarray(found[order], dtype=np.float64)


def _order_of(f: list[list[float]] | list[tuple[float, float]], p: list[list[float]]
              ) -> list[int] | None:
    """:func:`_obvious_order` on lists of points (x, y) [px]: the found point of each
    predicted one, or None."""
    order, dmax = [], 0.0
    for px, py in p:
        d2 = [(fx - px) ** 2 + (fy - py) ** 2 for fx, fy in f]
        j = min(range(len(f)), key=d2.__getitem__)
        order.append(j)
        dmax = max(dmax, d2[j])
    if len(set(order)) != len(p):
        return None
    gap2 = min((ax - bx) ** 2 + (ay - by) ** 2
               for i, (ax, ay) in enumerate(p) for bx, by in p[i + 1:])
    slack = math.sqrt(gap2) - 2.0 * math.sqrt(dmax)
    if slack <= 0.0:
        return None
    dx = [f[j][0] - px for j, (px, _) in zip(order, p, strict=True)]
    dy = [f[j][1] - py for j, (_, py) in zip(order, p, strict=True)]
    mx, my = sum(dx) / len(dx), sum(dy) / len(dy)
    cost = sum((x - mx) ** 2 + (y - my) ** 2 for x, y in zip(dx, dy, strict=True))
    if cost + 0.1 * (mx * mx + my * my) >= 0.99 * slack * slack / 2.0:
        return None
    return order


def match_subset(found: F64, pred_px: F64) -> tuple[list[int], F64]:
    """Like :func:`match_order` when fewer points than predicted were found: the predicted
    points (indices) that ``found`` (m < n or m >= n) stand for, by the same shape cost."""
    n, m = len(pred_px), min(len(found), len(pred_px))
    if len(found) >= n:
        return list(range(n)), match_order(found, pred_px)
    best: tuple[list[int], F64] = (list(range(m)), found[:m])
    best_cost = math.inf
    for pts in itertools.permutations(range(n), m):
        diff = found - pred_px[list(pts)]
        shift = diff.mean(axis=0)
        cost = float(((diff - shift) ** 2).sum() + 0.1 * (shift**2).sum())
        if cost < best_cost:
            best, best_cost = (list(pts), found), cost
    return best


def _layout_score(group: tuple[Blob, ...]) -> float:
    """Total area x (1 - layout residual / MAX_LAYOUT_RESID) [px^2], or -1 if inconsistent.

    Consistent = similar radii (ratio <= MAX_RADIUS_RATIO), separation >= 2.5 radii, a convex
    quadrilateral in TL, TR, BR, BL order, and an affine fit of s* within MAX_LAYOUT_RESID.
    """
    r = np.array([b.radius for b in group])
    if r.max() > MAX_RADIUS_RATIO * r.min():
        return -1.0
    p = np.array([[b.x, b.y] for b in group])
    d = np.linalg.norm(p[:, None] - p[None, :], axis=2)
    if d[np.triu_indices(4, 1)].min() < 2.5 * r.max():
        return -1.0
    q = order_layout(p)
    if not cv2.isContourConvex(q[[0, 1, 3, 2]].astype(np.float32)):
        return -1.0
    resid = layout_residual(q)
    if resid > MAX_LAYOUT_RESID:
        return -1.0
    return float(sum(b.area for b in group)) * (1.0 - resid / MAX_LAYOUT_RESID)


def layout_residual(q: F64) -> float:
    """RMS residual of the best affine map s* -> ``q`` (4, 2), over the spread of q [-]."""
    x = np.c_[DESIRED_LAYOUT, np.ones(N_POINTS)]
    m, *_ = np.linalg.lstsq(x, q, rcond=None)
    spread = float(np.linalg.norm(q - q.mean(axis=0), axis=1).mean())
    return float(np.sqrt(((q - x @ m) ** 2).sum(axis=1).mean())) / max(spread, 1e-9)


def order_layout(p: F64) -> F64:
    """4 points (4, 2) [px] sorted as s*: TL, TR, BL, BR (top pair by v, each pair by u)."""
    by_v = p[np.argsort(p[:, 1], kind="stable")]
    top = by_v[:2][np.argsort(by_v[:2, 0], kind="stable")]
    bottom = by_v[2:][np.argsort(by_v[2:, 0], kind="stable")]
    return np.asarray(np.vstack([top, bottom]), dtype=np.float64)


def acquire(blobs: list[Blob]) -> F64 | None:
    """The 4 dots (4, 2) [px] in s* order from all candidates, or None if none fit.

    The ``ACQUIRE_CANDIDATES`` largest dot-like blobs are combined 4 at a time; the best
    :func:`_layout_score` wins (large, and shaped like s* up to an affine map).
    """
    cand = sorted(blobs, key=lambda b: -b.area * b.circularity)[:ACQUIRE_CANDIDATES]
    best, best_score = None, 0.0
    for group in itertools.combinations(cand, N_POINTS):
        score = _layout_score(group)
        if score > best_score:
            best, best_score = group, score
    if best is None:
        return None
    return order_layout(np.array([[b.x, b.y] for b in best]))


class BlobTracker(Tracker):
    """Dot tracker; see the module docstring. ``window_px`` = search radius [px]."""

    name = "blobs"
    image_only = True  # nothing kept between calls (the kernel's scratch is zeroed at each)

    def __init__(self, width: int, height: int, window_px: float = 60.0,
                 polarity: str = "dark") -> None:
        if polarity not in ("dark", "light"):
            raise ValueError(f"blob polarity {polarity!r}: expected 'dark' or 'light'")
        self.width, self.height, self.window_px = int(width), int(height), float(window_px)
        self.polarity = polarity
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
            gray = gray_of(image, self.width, self.height)
            found = acquire(detect(gray, block=self.block)) if gray is not None else None
            if found is None:
                return finish(nan, [False] * N_POINTS, t0, c0, reason="no 4 dots found")
            return finish(self._paper(found), [True] * N_POINTS, t0, c0)
        pts, valid = self._detect_near(image, pred)
        if not all(valid):
            # re-acquire on the whole image (the prediction drifted, e.g. the robot did not
            # follow the open-loop inputs) and keep the dots in the prediction's order
            gray = gray_of(image, self.width, self.height)
            found = acquire(detect(gray, block=self.block)) if gray is not None else None
            if found is not None:
                return finish(self._paper(match_order(found, pred)), [True] * N_POINTS, t0, c0)
        return finish(self._paper(pts), valid, t0, c0)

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
        region = threshold(gray, (x0, y0), block=self.block)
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
    return BlobTracker(options.width, options.height, polarity=options.polarity)
