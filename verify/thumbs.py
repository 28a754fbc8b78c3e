"""Thumbnails of logged frames for the report's worst trigger intervals.

Made on demand: only the frames of at most :data:`MAX_THUMBS` intervals are decoded
(the intervals with the largest Lemma 2 ratio), each drawn with the audit-tracked
features (green circles), the true projection (red crosses, when the log has ground
truth) and the goal s* (grey squares), scaled to :data:`THUMB_WIDTH` px.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from replay.log import decode_image, open_log
from replay.plants.synthetic import to_pixels
from replay.types import F64

MAX_THUMBS = 20
THUMB_WIDTH = 240  # [px]


def worst_intervals(intervals: Sequence[Mapping[str, Any]],
                    lemma2_rows: Sequence[Mapping[str, Any]],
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


def _draw(img: np.ndarray, tracked: F64, truth: F64 | None, goal: F64) -> np.ndarray:
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img[:, :, :3].copy()
    h, w = bgr.shape[:2]
    scale = THUMB_WIDTH / w
    out = cv2.resize(bgr, (THUMB_WIDTH, max(1, round(h * scale))),
                     interpolation=cv2.INTER_AREA)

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
    return out


def thumbnails(log: str | Path, picks: Mapping[int, int], tracked: F64,
               truth: F64 | None, goal: Sequence[float]
               ) -> dict[int, tuple[bytes, tuple[int, int]]]:
    """``k_i -> (PNG bytes, (width, height) [px])`` of the frame at ``picks[k_i]`` with
    the features drawn; an interval whose frame is missing or does not decode gets no
    thumbnail."""
    want: dict[int, list[int]] = {}
    for k_i, step in picks.items():
        want.setdefault(step, []).append(k_i)
    out: dict[int, tuple[bytes, tuple[int, int]]] = {}
    if not want:
        return out
    g = np.asarray(goal, dtype=float)
    last = max(want)
    for st in open_log(log).iter_steps():
        if st.k in want:
            img = decode_image(st)
            if img is not None:
                t = truth[st.k] if truth is not None else None
                thumb = _draw(img, tracked[st.k], t, g)
                ok, buf = cv2.imencode(".png", thumb)
                size = (int(thumb.shape[1]), int(thumb.shape[0]))
                if ok:
                    out.update({k_i: (buf.tobytes(), size) for k_i in want[st.k]})
        if st.k >= last:
            break
    return out
