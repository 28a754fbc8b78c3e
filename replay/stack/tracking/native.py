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
import os
from pathlib import Path
from typing import Any

import numpy as np

from replay.stack.native import BuildError, build_shared, cache_dir, compiler, digest
from replay.types import F64

KERNEL_C = Path(__file__).with_name("blob_kernel.c")
OPT = "-O2"


class BlobKernel:
    """The loaded library: :meth:`refine` and :meth:`ellipse_resid` (not for threads)."""

    def __init__(self, lib: ctypes.CDLL) -> None:
        self._refine = lib.blob_refine
        self._refine.restype = ctypes.c_int
        vp, i, d = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
        self._refine.argtypes = [vp, ctypes.c_long, vp, ctypes.c_long, vp, i, i, vp, i, i, i,
                                 i, i, d, d, vp]
        self._resid = lib.ellipse_resid
        self._resid.restype = ctypes.c_double
        self._resid.argtypes = [vp, i, d, d, d, d, d, d, d, vp]
        self._out = np.zeros(2)
        self._out_ptr = self._out.ctypes.data
        self._work = np.zeros(1024)
        self._lib = lib  # keeps the library loaded

    def refine(self, roi: Any, bw: Any, own: Any, inv: F64, disc: tuple[int, int, int],
               origin: tuple[int, int], min_contrast: float, max_spread: float
               ) -> tuple[int, float, float]:
        """``blob_refine`` of the C file: (1, col, row) [px], (0, nan, nan) if rejected, (-1,
        nan, nan) where the numpy code must decide (part of the border is another blob).
        ``roi``/``bw``: uint8 views with unit column stride; ``own`` contiguous."""
        code = self._refine(roi.ctypes.data, roi.strides[0], bw.ctypes.data, bw.strides[0],
                            own.ctypes.data, roi.shape[0], roi.shape[1], inv.ctypes.data,
                            disc[0], disc[1], disc[2], origin[0], origin[1], min_contrast,
                            max_spread, self._out_ptr)
        if code != 1:
            return code, math.nan, math.nan
        return 1, float(self._out[0]), float(self._out[1])

    def ellipse_resid(self, xy: Any, mx: float, my: float, c00: float, c01: float,
                      c11: float, det: float, m00: float) -> float:
        """``ellipse_resid`` of the C file for the contour points ``xy`` ((m, 1, 2) int32,
        contiguous, as cv2.findContours gives them)."""
        m = int(xy.shape[0])
        if 2 * m > self._work.size:
            self._work = np.zeros(2 * m)
        return float(self._resid(xy.ctypes.data, m, mx, my, c00, c01, c11, det, m00,
                                 self._work.ctypes.data))


@functools.lru_cache(maxsize=1)
def blob_kernel() -> BlobKernel | None:
    """The compiled kernel (built on first use), or None (module docstring)."""
    if os.environ.get("STIBVS_BLOB_COMPILE", "1") == "0":
        return None
    cc = compiler()
    if cc is None:
        return None
    text = KERNEL_C.read_text()
    path = cache_dir() / f"blobs-{digest(OPT, text)}.so"
    try:
        if not path.exists():
            build_shared(cc, [("blob_kernel", text, OPT)], path)
        return BlobKernel(ctypes.CDLL(str(path)))
    except (OSError, BuildError):
        return None
