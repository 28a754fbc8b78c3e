"""Thumbnails of logged frames for the report's worst trigger intervals.

Made on demand for at most :data:`MAX_THUMBS` intervals (the intervals with the largest
Lemma 2 ratio), each drawn with the audit-tracked features (green circles), the true
projection (red crosses, when the log has ground truth) and the goal s* (grey squares),
on the frame scaled to :data:`THUMB_WIDTH` px, from the decimated copy the audit
tracking's own pass over the log keeps (:func:`verify.load.load_history` with
``small_width``: the log is read once).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from replay.plants.synthetic import to_pixels
from replay.types import F64, Cell

MAX_THUMBS = 20
THUMB_WIDTH = 240  # [px]


def worst_intervals(intervals: Sequence[Mapping[str, Cell]],
                    lemma2_rows: Sequence[Mapping[str, Cell]],
                    limit: int = MAX_THUMBS) -> dict[int, int]:
    """``k_i -> step`` for the ``limit`` intervals with the largest Lemma 2 ratio; the
    step is the one of the interval's largest ratio (the frame the ratio concerns)."""
    best: dict[int, tuple[float, int]] = {}
    for r in lemma2_rows:
        ratio = float(r["ratio"])
        k_i = int(r["k_i"])
        if math.isfinite(ratio) and (k_i not in best or ratio > best[k_i][0]):
            best[k_i] = (ratio, int(r["step"]))
    known = {int(iv["k_i"]) for iv in intervals}
    ranked = sorted((v for v in best.items() if v[0] in known), key=lambda kv: -kv[1][0])
    return {k_i: step for k_i, (_, step) in ranked[:limit]}


def _draw(small: NDArray[np.uint8], size: tuple[int, int], tracked: F64, truth: F64 | None,
          goal: F64) -> NDArray[np.uint8]:
    """The decimated frame ``small`` scaled to :data:`THUMB_WIDTH`, in colour, with the
    features drawn; ``size`` is the camera's (width, height) [px] the features refer to."""
    bgr = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR) if small.ndim == 2 else small[:, :, :3]
    w, h = size
    out = cv2.resize(bgr, (THUMB_WIDTH, max(1, round(h * THUMB_WIDTH / w))),
                     interpolation=cv2.INTER_AREA)
    scale = out.shape[1] / w

    def pts(s: F64) -> list[tuple[int, int]]:
        px = to_pixels(s, w, h) * scale
        return [(round(x), round(y)) for x, y in px if math.isfinite(x) and math.isfinite(y)]

    for p in pts(goal):
        cv2.rectangle(out, (p[0] - 3, p[1] - 3), (p[0] + 3, p[1] + 3), (150, 150, 150), 1)
    if truth is not None:
        for p in pts(truth):
            cv2.drawMarker(out, p, (0, 0, 230), cv2.MARKER_CROSS, 9, 1)
    for p in pts(tracked):
        cv2.circle(out, p, 4, (0, 190, 0), 1)
    return np.asarray(out, dtype=np.uint8)


def thumbnails(frames: Mapping[int, NDArray[np.uint8]], size: tuple[int, int],
               picks: Mapping[int, int], tracked: F64, truth: F64 | None,
               goal: Sequence[float]) -> dict[int, tuple[bytes, tuple[int, int]]]:
    """``k_i -> (PNG bytes, (width, height) [px])`` of the frame at ``picks[k_i]`` (from
    ``frames``: step -> frame decimated to at least :data:`THUMB_WIDTH`; ``size``: the camera's
    (width, height) [px]) with the features drawn; an interval whose frame is missing
    (not logged, or it did not decode) gets no thumbnail."""
    out: dict[int, tuple[bytes, tuple[int, int]]] = {}
    g = np.asarray(goal, dtype=float)
    for k_i, step in picks.items():
        small = frames.get(step)
        if small is None:
            continue
        thumb = _draw(small, size, tracked[step], truth[step] if truth is not None else None, g)
        ok, buf = cv2.imencode(".png", thumb)
        if ok:
            out[k_i] = (buf.tobytes(), (int(thumb.shape[1]), int(thumb.shape[0])))
    return out
