"""One dot candidate of the blob tracker (:mod:`replay.stack.tracking.blobs`): the shape
tests of its contour and its sub-pixel centre.

:func:`dot` measures one contour of a thresholded region: :func:`candidate` (area,
bounding-box fill, circularity and the residual of the moment ellipse: a whole dot, not a
square or a fragment), then :func:`refine` (the centre from the intensity moments of a
small ROI around it, weights ``plane - I`` over the blob dilated by a few px, ``plane`` =
the board's level fitted to the ROI border, with a contrast and cleanliness check). With
the compiled kernel (:mod:`replay.stack.tracking.native`) one C call does both, with the
same bits as the numpy code here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from cv2.typing import MatLike
from numpy.typing import NDArray

from replay.stack.tracking.native import BlobKernel, blob_kernel
from replay.types import F64

U8 = NDArray[np.uint8]
Addresses = tuple[tuple[int, int], tuple[int, int]]  # (address, row stride [bytes]) x 2
Contour = MatLike  # (m, 1, 2) int32 from cv2.findContours
MIN_AREA = 12.0  # smallest dot [px^2] (radius ~2 px)
MIN_CIRCULARITY = 0.78  # 4 pi A / P^2 (small digitised discs reach 0.83; squares 0.70-0.87)
MAX_ELLIPSE_RESID = 0.9  # contour vs moment ellipse [px] (discs <= 0.6, squares >= 1.1)
#: the residual's limit per px of equivalent radius where ``blob_residual = "relative"``
#: (ours): pixel noise moves a thresholded edge by about a pixel whatever the dot's size
#: (discs of radius 20 px under 8 grey levels of noise and 1.2 px of blur: up to 1.11 px,
#: 0.055 r), a square's corners by a quarter of its equivalent radius (0.25 r at sides of
#: 20-40 px)
RESID_PER_RADIUS = 0.1
MIN_CONTRAST = 40.0  # board minus dot [grey levels]
MAX_BG_SPREAD = 0.35  # robust std of the ROI border / contrast [-] (shaded boards reach 0.3)
MIN_FILL, MAX_FILL = 0.55, 0.86  # contour area / its bbox (disc 0.785, tilted ellipse > 0.6)
MAX_FILL_SMALL = 0.95  # the same below 200 px^2, where digitisation spreads discs to 0.7-0.94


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


def roi(box: tuple[int, int, int, int], bounds: tuple[int, int, int, int]
         ) -> tuple[int, int, int, int]:
    """:func:`_refine`'s ROI (x0, y0, x1, y1) around the bounding box ``box`` (x, y, w, h):
    the box grown by :func:`_pad`, clipped to ``bounds`` (x0, y0, x1, y1) [px]."""
    x, y, w, h = box
    pad = _pad(box)
    return (max(x - pad, bounds[0]), max(y - pad, bounds[1]), min(x + w + pad, bounds[2]),
            min(y + h + pad, bounds[3]))


def _roi_geometry(box: tuple[int, int, int, int], shape: tuple[int, ...]
                  ) -> tuple[tuple[int, int, int, int], tuple[int, int, int]]:
    """:func:`_refine`'s ROI (x0, y0, x1, y1) of ``box`` in an image of ``shape`` (h, w)
    and its weight disc as :func:`_disc`'s key (centre and radius in halves of a pixel:
    radius max(w, h) / 2 + pad - 1)."""
    x, y, w, h = box
    x0, y0, x1, y1 = roi(box, (0, 0, shape[1], shape[0]))
    pad = _pad(box)
    return (x0, y0, x1, y1), (2 * (x - x0) + w - 1, 2 * (y - y0) + h - 1,
                              max(w, h) + 2 * pad - 2)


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
    (x0, y0, x1, y1), disc_key = _roi_geometry(box, gray.shape)
    patch = gray[y0:y1, x0:x1]
    kernel = blob_kernel()
    if kernel is not None and addr is not None:  # the same bits as below (native.py)
        if kernel.fill(c, (x0, y0), *patch.shape) is None:  # drawContours' pixels (native.py)
            cv2.drawContours(kernel.scratch(*patch.shape), [c], -1, 1, -1, offset=(-x0, -y0))
        (ga, gs), (ba, bs) = addr
        code, col, row = kernel.refine((ga + y0 * gs + x0, gs), (ba + y0 * bs + x0, bs),
                                       patch.shape, (x - x0, y - y0, w, h),
                                       _inverse_address(y1 - y0, x1 - x0)[1], disc_key,
                                       (x0 + origin[0], y0 + origin[1]), MIN_CONTRAST,
                                       MAX_BG_SPREAD)
        if code >= 0:
            return (col, row) if code == 1 else None
    own_u8 = np.zeros(patch.shape, dtype=np.uint8)
    cv2.drawContours(own_u8, [c], -1, 1, -1, offset=(-x0, -y0))
    own = own_u8.view(np.bool_)
    border = _border(patch)
    found = _contrast_ok(patch, border, own)
    if found is None:
        return None
    a, b, d = _background_plane(patch.shape, border, *found)
    disc = _disc(y1 - y0, x1 - x0, *disc_key)  # radius max(w, h) / 2 + pad - 1
    mask = bw[y0:y1, x0:x1] == 0
    mask |= own
    mask &= disc
    mu8 = mask.view(np.uint8)
    g = cv2.moments(mu8)  # 0/1 already (binaryImage=True is slower)
    i = cv2.moments(patch * mu8)
    total = a * g["m00"] + b * g["m10"] + d * g["m01"] - i["m00"]
    if total <= 0.0:
        return None
    sx = a * g["m10"] + b * g["m20"] + d * g["m11"] - i["m10"]
    sy = a * g["m01"] + b * g["m11"] + d * g["m02"] - i["m01"]
    return (x0 + origin[0]) + sx / total, (y0 + origin[1]) + sy / total


CLIPPED = object()  # dot: the window clips the blob's ROI (the window cannot tell)


def dot(c: Contour, shape: tuple[int, int], box: tuple[int, int, int, int], clipped: bool,
         gray: U8, bw: U8, origin: tuple[int, int], addr: Addresses, resid_rel: float = 0.0
         ) -> tuple[float, float, float, float] | object | None:
    """The dot of contour ``c`` (bounding box ``box`` in ``gray``'s and ``bw``'s pixels, in a
    region of ``shape``): (column, row [px, + ``origin``], area [px^2], circularity) by
    :func:`_candidate` and :func:`_refine`; None if it is not one (or fails the contrast
    check), :data:`CLIPPED` for a dot whose ROI ``clipped`` says a window cuts;
    ``resid_rel`` as in :func:`resid_limit`. With the compiled kernel, one call does both
    (``blob_candidate``: the same bits)."""
    kernel = _shape_kernel()
    if kernel is None or c.dtype != np.int32:
        cand = _candidate(c, shape, box, resid_rel)
        if cand is None:
            return None
        if clipped:
            return CLIPPED
        xy = _refine(gray, bw, c, box, origin, addr)
        return None if xy is None else (xy[0], xy[1], cand[0], cand[1])
    x, y, w, h = box
    (x0, y0, x1, y1), disc_key = _roi_geometry(box, gray.shape)
    (ga, gs), (ba, bs) = addr
    params = (w, h, int(clipped), ga + y0 * gs + x0, gs, ba + y0 * bs + x0, bs, y1 - y0,
              x1 - x0, x - x0, y - y0, _inverse_address(y1 - y0, x1 - x0)[1], *disc_key,
              x0, y0, x0 + origin[0], y0 + origin[1])
    code, area, circ, col, row = kernel.candidate(c, 0.05 * shape[0] * shape[1], params,
                                                  resid_rel)
    if code == 1:
        return col, row, area, circ
    if code == -2:
        return CLIPPED
    if code in (0, 2):
        return None
    xy = _refine(gray, bw, c, box, origin, addr)  # the numpy refine, or drawContours
    return None if xy is None else (xy[0], xy[1], area, circ)


def boxes_ok(contours: list[Contour], hier: MatLike, shape: tuple[int, int],
              near: F64 | None, within: float) -> list[tuple[int, tuple[int, int, int, int]]]:
    """(index, bounding box) of the outer contours (of 8 points or more) whose box passes
    :func:`box_ok`, with ``near`` (n, 2) [px, region pixels] or None (no distance test)."""
    pts = None if near is None else near.tolist()
    out = []
    for i, (c, hi) in enumerate(zip(contours, hier.tolist(), strict=True)):
        if hi[3] == -1 and len(c) >= 8:
            x, y, w, h = cv2.boundingRect(c)
            box = (x, y, w, h)
            if box_ok(box, shape, pts, within + 2.0):
                out.append((i, box))
    return out


def box_ok(box: tuple[int, int, int, int], shape: tuple[int, int],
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


def resid_limit(area: float, resid_rel: float) -> float:
    """The ellipse residual's limit [px] of a blob of ``area`` [px^2]:
    :data:`MAX_ELLIPSE_RESID`, or ``resid_rel`` times its equivalent radius where larger
    (``resid_rel = 0``: the fixed limit alone)."""
    return max(MAX_ELLIPSE_RESID, resid_rel * math.sqrt(area / math.pi))


def _candidate(c: Contour, shape: tuple[int, int], box: tuple[int, int, int, int],
               resid_rel: float = 0.0) -> tuple[float, float] | None:
    """(area [px^2], circularity) if contour ``c`` (its bounding box ``box`` passed
    :func:`box_ok`) looks like a whole dot, the residual within :func:`resid_limit`."""
    w, h = box[2], box[3]
    kernel = _shape_kernel()
    if kernel is not None and c.dtype == np.int32:  # the same bits as below (native.py)
        return kernel.shape(c, w, h, 0.05 * shape[0] * shape[1], resid_rel)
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
    if circ < MIN_CIRCULARITY or resid > resid_limit(area, resid_rel):
        return None
    return area, circ
