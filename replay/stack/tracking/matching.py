"""Which blobs are the target's dots: the points a prediction's dots take
(:func:`assign`, :func:`match_order`), and the 4 dots of a frame without a prediction
(:func:`acquire`: the most dot-like blobs combined 4 at a time, the combination shaped
most like s* wins, ordered as s*).
"""

from __future__ import annotations

import functools
import itertools
import math

import cv2
import numpy as np
from numpy.typing import NDArray

from replay.stack.tracking.dots import Blob
from replay.types import F64

N_POINTS = 4
MAX_RADIUS_RATIO = 1.6  # largest / smallest dot radius in one acquisition [-]
ACQUIRE_CANDIDATES = 8  # blobs combined 4 at a time when acquiring
MAX_LAYOUT_RESID = 0.15  # affine fit of s* to an acquired quadruple, relative [-]
DESIRED_LAYOUT = np.array([[-61.0, -38.0], [60.0, -38.0], [-56.0, 95.0], [62.0, 92.0]])  # s*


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
