"""Read a log (a recording or a replay trace) into an :class:`AuditInput`.

*Audit tracking*: the tracker of the log's scenario is run on EVERY frame, stored apart
from the controller's own tracking and never counted as VTA calls. Each frame's search
window (and the order of the points) comes from the previous frame's audit features;
where there are none (the first frame, after a loss) from the features the controller
logged at that step, else the logged plan's prediction, else (step 0) the scenario's
initial features, as the controller's own first search did, else the last frame with
every feature. At a step where the
controller logged its features, the audit's points follow their order (a permutation
only, never their values): a tracker that acquires the dots by their layout in the image
numbers them differently under a large rotation about the optical axis, and every
comparison with the logged plan would then be between swapped points
(:func:`follow_order`). A replay trace has no frames: there the audit features are the
ground truth it carries (``source = "ground truth"``), or, for a real robot's trace, the
features the controller measured at its triggers (NaN between). A real robot's trace
with a pose topic carries ground truth too (its ``truth_source`` metadata says which);
the notes then say which truth and which inputs the audits use.

``small_width`` keeps every frame decimated to at least that width [px] (every m-th pixel,
m = width // small_width: a copy of a few microseconds, where filtering every frame
would cost more than reading the log again; ``Loaded.small_frames``), so the report
draws its thumbnails without reading the log again.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from replay.config.scenario import Scenario
from replay.engine.build import build_tracker
from replay.log import decode_image, open_log
from replay.log.provenance import logged_scenario
from replay.runs.log import reference_image
from replay.stack.scene import build_scene
from replay.types import F64, Observation, StepRecord
from verify.history import AuditInput, make_input

U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class Loaded:
    """An audit input and where its per-frame features came from."""

    path: Path
    input: AuditInput
    audit_source: str  # "tracked" (audit tracking on every frame), "ground truth", "log"
    audit_ms_total: float  # time spent on audit tracking [ms] (not VTA time)
    truncated_at: str | None
    notes: tuple[str, ...] = ()  # what the reader recovered (cut off, corrupt summary, ...)
    small_frames: dict[int, U8] = field(default_factory=dict)  # step -> decimated frame


def follow_order(s: F64, ref: F64 | None) -> F64:
    """``s`` (2n,) [px] with its points permuted to the order of ``ref`` (2n,) [px]: the
    permutation with the smallest summed squared distance to ``ref``'s points. ``s`` as
    it is when either has a non-finite coordinate."""
    if ref is None or not (np.all(np.isfinite(s)) and np.all(np.isfinite(ref))):
        return s
    p, q = s.reshape(-1, 2), np.asarray(ref, dtype=float).reshape(-1, 2)
    d = ((q[:, None, :] - p[None, :, :]) ** 2).sum(axis=2)  # (ref point, s point)
    n = len(p)
    if np.array_equal(d.argmin(axis=1), np.arange(n)):  # each nearest its own: in order
        return s
    best = min(itertools.permutations(range(n)), key=lambda o: sum(d[i, o[i]] for i in range(n)))
    return np.asarray(p[list(best)].reshape(-1), dtype=np.float64)


def _prediction(sc: Scenario, records: list[StepRecord], k: int, prev: F64 | None,
                last_trigger: int | None, stale: F64 | None) -> F64 | None:
    """The audit tracker's prediction at step ``k`` (module docstring): ``prev`` (the
    previous frame's features), the logged features, the plan's prediction, s(0) at step
    0, else ``stale`` (the last frame with every feature)."""
    if prev is not None:
        return prev
    rec = records[k]
    if rec.measured is not None and np.all(np.isfinite(rec.measured)):
        return np.asarray(rec.measured, dtype=float)
    if last_trigger is not None:
        plan = records[last_trigger].plan
        j = k - last_trigger
        if plan is not None and j < plan.states.shape[0]:
            return np.asarray(plan.states[j], dtype=float)
    if k == 0:
        return np.asarray(sc.target.initial_features, dtype=float)
    return stale


def _shrink(img: U8, width: int) -> U8:
    """Every m-th pixel of ``img`` (m = its width // ``width``, at least 1), a copy."""
    m = max(1, img.shape[1] // width)
    return np.ascontiguousarray(img[::m, ::m])


def load_history(path: str | Path, small_width: int = 0) -> Loaded:
    """Read ``path``; every fault is a one-line LogError/ConfigError naming the file.
    ``small_width`` > 0 [px]: keep every frame decimated to at least that width
    (``Loaded.small_frames``)."""
    p = Path(path)
    reader = open_log(p)
    reader.require_steps()
    sc = logged_scenario(reader)
    scene = build_scene(sc)
    tracker = build_tracker(sc, reference_image(reader))
    records: list[StepRecord] = []
    feats: list[F64] = []
    small: dict[int, U8] = {}
    prev: F64 | None = None
    stale: F64 | None = None
    last_trigger: int | None = None
    has_frames = False
    ms = 0.0
    nan = np.full(len(sc.target.desired_features), np.nan)
    for step in reader.iter_steps():
        k = len(records)
        rec = step.record
        records.append(rec)
        if rec.triggered:
            last_trigger = k
        if step.image_bytes is None:
            feats.append(nan)
            continue
        has_frames = True
        img = decode_image(step)
        if small_width > 0 and img is not None:
            small[k] = _shrink(img, small_width)
        pred = _prediction(sc, records, k, prev, last_trigger, stale)
        tr = tracker.track(Observation(k=step.k, t_ns=step.t_ns, image=img), pred)
        ms += tr.ms
        ok = np.repeat(np.asarray(tr.valid, dtype=bool), 2)
        s = follow_order(np.where(ok, tr.features, np.nan), rec.measured)
        feats.append(s)
        prev = s if np.all(np.isfinite(s)) else None
        stale = prev if prev is not None else stale
    audit, source = _audit_features(sc, records, feats, has_frames)
    inp = make_input(sc, records, audit, meta=reader.meta, z_star=scene.z_star)
    trunc = None if reader.truncated_at is None else str(reader.truncated_at)
    notes = [*reader.notes, *([f"ground truth: {inp.truth_source}"] if inp.truth_source else []),
             *([f"inputs: {inp.input_source}"] if inp.received is not None else [])]
    return Loaded(p, inp, source, ms, trunc, tuple(notes), small)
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
