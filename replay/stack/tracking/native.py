"""The blob tracker's per-blob arithmetic compiled (``blob_kernel.c``, built by
:mod:`replay.stack.native` on first use and cached as ``blobs-<key>.so``).

:func:`blob_kernel` is None, and :mod:`replay.stack.tracking.blobs` computes in numpy,
when there is no C compiler, the build fails, or ``STIBVS_BLOB_COMPILE=0``. Both paths
give the same bits (the C code repeats the Python operations in their order; a test
compares them on rendered frames), so a log recorded with one replays with the other.
"""

from __future__ import annotations

import ctypes
import functools
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from replay.stack.native import digest, load_library

if TYPE_CHECKING:
    from cv2.typing import MatLike  # a contour as cv2.findContours gives it

KERNEL_C = Path(__file__).with_name("blob_kernel.c")
OPT = "-O3"  # integer loops vectorised; no floating-point reassociation without -ffast-math


class BlobKernel:
    """The loaded library: :meth:`adaptive_dark` (and :meth:`adaptive_dark_rect`),
    :meth:`candidate` (:meth:`shape`, :meth:`fill` and :meth:`refine` in one call, each also
    on its own) and :meth:`ellipse_resid`; its buffers are reused from call to call (not
    for threads)."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        self._refine = lib.blob_refine
        self._refine.restype = ctypes.c_int
        vp, i, d, lg = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_long
        self._refine.argtypes = [vp, lg, vp, lg, vp, i, i, i, i, i, i, vp, i, i, i, i, i, d, d,
                                 vp]
        self._resid = lib.ellipse_resid
        self._resid.restype = ctypes.c_double
        self._resid.argtypes = [vp, i, d, d, d, d, d, d, d, vp]
        self._out = np.zeros(4)
        self._out_ptr = self._out.ctypes.data
        self._work = np.zeros(1024)
        self._work_ptr = self._work.ctypes.data
        self._shape = lib.blob_shape
        self._shape.restype = ctypes.c_int
        self._shape.argtypes = [vp, i, i, i, vp, vp, vp]
        self._xy = np.zeros(1 << 14, dtype=np.int32)  # a contour's points, copied in
        self._xy_ptr = self._xy.ctypes.data
        self._limits = np.zeros(10)
        self.limits_set = False
        self._limits_ptr = self._limits.ctypes.data
        self._candidate = lib.blob_candidate
        self._candidate.restype = ctypes.c_int
        self._candidate.argtypes = [vp, i, vp, vp, vp, vp, vp, vp]
        self._ip = np.zeros(19, dtype=np.int64)
        self._ip_ptr = self._ip.ctypes.data
        self._colsum = np.zeros(4096, dtype=np.int32)
        self._dark_rect = lib.adaptive_dark_rect
        self._dark_rect.restype = ctypes.c_int
        self._dark_rect.argtypes = [vp, lg, i, i, i, i, i, i, i, i, vp, lg, vp]
        self._fill = lib.blob_fill
        self._fill.restype = ctypes.c_int
        self._fill.argtypes = [vp, i, i, i, vp, i, i, vp]
        self._cross = np.zeros(1 << 12, dtype=np.int32)
        self._cross_ptr = self._cross.ctypes.data
        self._own = np.zeros(1 << 14, dtype=np.uint8)
        self._own_ptr = self._own.ctypes.data
        self._lib = lib  # keeps the library loaded

    def _load(self, xy: MatLike, h: int, w: int) -> int:
        """Copy the contour ``xy`` ((m, 1, 2) int32) into the points buffer, with room for
        its work and for an (h, w) ROI's filled contour and crossings; m."""
        m = int(xy.shape[0])
        if 2 * m > self._xy.size or 2 * m > self._work.size:
            self._xy = np.zeros(4 * m, dtype=np.int32)
            self._xy_ptr = self._xy.ctypes.data
            self._work = np.zeros(4 * m)
            self._work_ptr = self._work.ctypes.data
        if 2 * (h + 1) + m > self._cross.size:
            self._cross = np.zeros(2 * (2 * (h + 1) + m), dtype=np.int32)
            self._cross_ptr = self._cross.ctypes.data
        if h * w > self._own.size:
            self._own = np.zeros(2 * h * w, dtype=np.uint8)
            self._own_ptr = self._own.ctypes.data
        self._xy[: 2 * m] = xy.reshape(-1)
        return m

    def scratch(self, h: int, w: int) -> NDArray[np.uint8]:
        """A zeroed (h, w) uint8 array for the blob's filled contour (``own`` of
        :meth:`refine`); it is the same memory at every call."""
        if h * w > self._own.size:
            self._own = np.zeros(2 * h * w, dtype=np.uint8)
            self._own_ptr = self._own.ctypes.data
        own = self._own[: h * w].reshape(h, w)
        own.fill(0)
        return own

    def refine(self, gray: tuple[int, int], bw: tuple[int, int], shape: tuple[int, int],
               box: tuple[int, int, int, int], inv: int, disc: tuple[int, int, int],
               origin: tuple[int, int], min_contrast: float, max_spread: float
               ) -> tuple[int, float, float]:
        """``blob_refine`` of the C file on the ROI of ``shape`` (h, w) whose first grey
        level and mask byte are at the addresses ``gray`` and ``bw`` (address, row stride
        [bytes]), the filled contour in :meth:`scratch`, the blob's ``box`` (x, y, w, h)
        [ROI pixels] and the address ``inv`` of the border design's inverse normal matrix:
        (1, col, row) [px], (0, nan, nan) if rejected, (-1, nan, nan) where the numpy code
        must decide (part of the border is another blob)."""
        code = self._refine(gray[0], gray[1], bw[0], bw[1], self._own_ptr, shape[0],
                            shape[1], *box, inv, *disc, *origin, min_contrast, max_spread,
                            self._out_ptr)
        if code != 1:
            return code, math.nan, math.nan
        return 1, float(self._out[0]), float(self._out[1])

    def set_limits(self, limits: tuple[float, ...]) -> None:
        """The thresholds of :meth:`shape` and :meth:`candidate` (``dp`` of
        ``blob_candidate`` but the largest area and the residual's limit per px of radius,
        which they set at every call)."""
        self._limits[:9] = limits
        self.limits_set = True

    def shape(self, xy: MatLike, w: int, h: int, max_area: float, resid_rel: float = 0.0
              ) -> tuple[float, float] | None:
        """``blob_shape`` of the C file for the contour ``xy`` ((m, 1, 2) int32, as
        cv2.findContours gives it) with the bounding box ``w`` x ``h`` [px] and the ellipse
        residual's limit per px of equivalent radius ``resid_rel`` (0: the fixed limit
        alone): (area [px^2], circularity) of a dot, or None."""
        m = self._load(xy, 0, 0)
        self._limits[1] = max_area
        self._limits[9] = resid_rel
        if not self._shape(self._xy_ptr, m, w, h, self._limits_ptr, self._work_ptr,
                           self._out_ptr):
            return None
        return float(self._out[0]), float(self._out[1])

    def adaptive_dark(self, gray: NDArray[np.uint8], block: int, offset: int
                      ) -> NDArray[np.uint8] | None:
        """The dark mask (0 / 255, a new (h, w) array) of the uint8 image ``gray`` (rows
        contiguous), ``cv2.adaptiveThreshold``'s pixels for an odd ``block`` below 127 (see
        the C file), None otherwise: :meth:`adaptive_dark_rect` on the whole image."""
        out = np.empty(gray.shape, dtype=np.uint8)
        h, w = gray.shape
        return out if self.adaptive_dark_rect(gray, block, offset, (0, 0, w, h), out) else None

    def adaptive_dark_rect(self, gray: NDArray[np.uint8], block: int, offset: int,
                           rect: tuple[int, int, int, int], out: NDArray[np.uint8]) -> bool:
        """``adaptive_dark_rect`` of the C file: the dark mask's pixels in ``rect`` (x0, y0,
        x1, y1) [px] of ``gray`` alone, written to the same pixels of ``out`` (a contiguous
        uint8 array of ``gray``'s shape); False, and ``out`` untouched, for an even block,
        one of 127 or more, rows not contiguous or ``rect`` not inside ``gray``."""
        h, w = gray.shape
        x0, y0, x1, y1 = rect
        if (block % 2 == 0 or block >= 127 or gray.strides[1] != 1 or out.shape != (h, w)
                or not out.flags.c_contiguous):
            return False
        if 2 * (x1 - x0) + 2 * block > self._colsum.size:
            self._colsum = np.zeros(2 * (2 * (x1 - x0) + 2 * block), dtype=np.int32)
        code: int = self._dark_rect(gray.ctypes.data, gray.strides[0], h, w, block, offset,
                                    x0, y0, x1, y1, out.ctypes.data + y0 * w + x0, w,
                                    self._colsum.ctypes.data)
        return code == 0

    def candidate(self, xy: MatLike, max_area: float, params: tuple[int, ...],
                  resid_rel: float = 0.0) -> tuple[int, float, float, float, float]:
        """``blob_candidate`` of the C file for the contour ``xy`` ((m, 1, 2) int32) with
        its ``ip`` ``params`` (the ROI's addresses among them) and ``resid_rel`` as in
        :meth:`shape`: (code, area [px^2], circularity, centre column, row [px]); the filled
        contour is in :meth:`scratch`."""
        m = self._load(xy, params[7], params[8])
        self._ip[:] = params
        self._limits[1] = max_area
        self._limits[9] = resid_rel
        code = self._candidate(self._xy_ptr, m, self._ip_ptr, self._limits_ptr,
                               self._work_ptr, self._own_ptr, self._cross_ptr, self._out_ptr)
        o = self._out.tolist()
        return code, o[0], o[1], o[2], o[3]

    def fill(self, xy: MatLike, origin: tuple[int, int], h: int, w: int
             ) -> NDArray[np.uint8] | None:
        """``blob_fill`` of the C file: :meth:`scratch` (h, w) holding the contour ``xy``
        ((m, 1, 2) int32) filled, shifted by ``-origin`` (x0, y0) [px]; None where the C
        code leaves it to ``cv2.drawContours`` (a contour not traced pixel by pixel)."""
        m = self._load(xy, h, w)
        if self._fill(self._xy_ptr, m, origin[0], origin[1], self._own_ptr, h, w,
                      self._cross_ptr) != 0:
            return None
        return self._own[: h * w].reshape(h, w)

    @property
    def last_resid(self) -> float:
        """The ellipse residual [px] of the last :meth:`shape` call (NaN if it rejected
        the contour before computing it)."""
        return float(self._out[2])

    def ellipse_resid(self, xy: MatLike, mx: float, my: float, c00: float, c01: float,
                      c11: float, det: float, m00: float) -> float:
        """``ellipse_resid`` of the C file for the contour points ``xy`` ((m, 1, 2) int32,
        contiguous, as cv2.findContours gives them)."""
        m = int(xy.shape[0])
        if 2 * m > self._work.size:
            self._work = np.zeros(2 * m)
            self._work_ptr = self._work.ctypes.data
        return float(self._resid(xy.ctypes.data, m, mx, my, c00, c01, c11, det, m00,
                                 self._work_ptr))


@functools.lru_cache(maxsize=1)
def blob_kernel() -> BlobKernel | None:
    """The compiled kernel (built on first use), or None (module docstring)."""
    text = KERNEL_C.read_text()
    lib, _ = load_library("blobs", digest(OPT, text), lambda: [("blob_kernel", text, OPT)],
                          "STIBVS_BLOB_COMPILE")
    return BlobKernel(lib) if lib is not None else None
