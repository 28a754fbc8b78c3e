"""The blob tracker against golden features that a simpler version of it gave on the same
frames (a per-blob numpy refinement and one search window, commit 96285d6):
within 0.01 px per feature, and the same valid points.

The frames are drawn by the synthetic plant's renderer (noise, blur, dots of several
sizes moving across the image); the predictions are the true features off by a fraction
of a pixel (a replay's prediction), by 20 px (the second, wider search), and absent (the
whole-frame acquisition). ``data/blobs-golden.json`` was written by running
``python tests/replay/stack/tracking/test_blobs_golden.py OLD_BLOBS.py`` with the old
``replay/stack/tracking/blobs.py`` (``git show 96285d6:replay/stack/tracking/blobs.py``).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from replay.plants import synthetic as synth
from replay.stack.tracking import BlobTracker
from replay.types import Observation

GOLDEN = Path(__file__).parent / "data" / "blobs-golden.json"
TOL_PX = 0.01
W, H = 640, 480


def cases() -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
    """(frame, prediction [px, paper frame] or None) of every golden case."""
    rng = np.random.default_rng(11)
    for k in range(36):
        shift = np.tile([40.0 * np.cos(k / 5.0), 30.0 * np.sin(k / 7.0)], 4)
        scale = 0.8 + 0.02 * k
        true = synth.DESIRED * scale + shift
        frame = synth.render(true, 10.0 + 0.5 * k, noise=2.0, blur=0.5 + 0.05 * k, seed=k,
                             color=k % 2 == 0)
        off = [rng.normal(0.0, 0.3, 8), np.tile([20.0, -6.0], 4), None][k % 3]
        yield frame, None if off is None else true + off


def track_all(tracker: BlobTracker) -> list[list[float | None]]:
    out = []
    for k, (frame, pred) in enumerate(cases()):
        f = tracker.track(Observation(k, 0, image=frame), pred).features
        out.append([float(v) if np.isfinite(v) else None for v in f])
    return out


def test_blob_tracker_matches_the_old_tracker() -> None:
    want = json.loads(GOLDEN.read_text())
    got = track_all(BlobTracker(W, H))
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        assert [v is None for v in g] == [v is None for v in w], k
        d = [abs(a - b) for a, b in zip(g, w, strict=True) if a is not None and b is not None]
        assert max(d, default=0.0) <= TOL_PX, (k, max(d))
    assert sum(v is not None for g in got for v in g) >= 8 * 30  # the cases do track


if __name__ == "__main__":  # write the golden file with the tracker module given
    spec = importlib.util.spec_from_file_location("old_blobs", sys.argv[1])
    assert spec is not None and spec.loader is not None
    old = importlib.util.module_from_spec(spec)
    sys.modules["old_blobs"] = old
    spec.loader.exec_module(old)
    GOLDEN.write_text(json.dumps(track_all(old.BlobTracker(W, H))) + "\n")
