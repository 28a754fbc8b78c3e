"""Read a log (a recording or a replay trace) into an :class:`AuditInput`.

*Audit tracking*: the tracker of the log's scenario is run on EVERY frame (each frame's
search window from the previous frame's features), stored apart from the controller's
own tracking and never counted as VTA calls. A replay trace has no frames: there the
audit features are the ground truth it carries (``source = "ground truth"``), or, for a
real robot's trace, the features the controller measured at its triggers (NaN between).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replay.config.scenario import Scenario
from replay.engine.build import build_tracker
from replay.engine.replay import logged_scenario, reference_image
from replay.log import decode_image, open_log
from replay.stack.scene import build_scene
from replay.types import F64, StepRecord
from verify.history import AuditInput, make_input


@dataclass(frozen=True)
class Loaded:
    """An audit input and where its per-frame features came from."""

    path: Path
    input: AuditInput
    audit_source: str  # "tracked" (audit tracking on every frame), "ground truth", "log"
    audit_ms_total: float  # time spent on audit tracking [ms] (not VTA time)
    truncated_at: str | None


def load_history(path: str | Path) -> Loaded:
    """Read ``path``; every fault is a one-line LogError/ConfigError naming the file."""
    p = Path(path)
    reader = open_log(p)
    sc = logged_scenario(reader)
    scene = build_scene(sc)
    tracker = build_tracker(sc, reference_image(reader))
    records: list[StepRecord] = []
    feats: list[F64] = []
    prev: F64 | None = None
    has_frames = False
    ms = 0.0
    nan = np.full(len(sc.target.desired_features), np.nan)
    for step in reader.iter_steps():
        records.append(step.record)
        if step.image_bytes is None:
            feats.append(nan)
            continue
        has_frames = True
        img = decode_image(step)
        from replay.types import Observation

        tr = tracker.track(Observation(k=step.k, t_ns=step.t_ns, image=img), prev)
        ms += tr.ms
        ok = np.repeat(np.asarray(tr.valid, dtype=bool), 2)
        s = np.where(ok, tr.features, np.nan)
        feats.append(s)
        prev = s if np.all(np.isfinite(s)) else prev
    audit, source = _audit_features(sc, records, feats, has_frames)
    inp = make_input(sc, records, audit, meta=reader.meta, z_star=scene.z_star)
    trunc = None if reader.truncated_at is None else str(reader.truncated_at)
    return Loaded(p, inp, source, ms, trunc)


def _audit_features(sc: Scenario, records: list[StepRecord], feats: list[F64],
                    has_frames: bool) -> tuple[F64, str]:
    n2 = len(sc.target.desired_features)
    if not records:
        return np.zeros((0, n2)), "log"
    if has_frames:
        return np.array(feats), "tracked"
    if all(r.truth is not None for r in records):
        return np.array([r.truth.features for r in records if r.truth is not None]), "ground truth"
    nan = np.full(n2, np.nan)
    return np.array([r.measured if r.measured is not None else nan for r in records]), "log"
