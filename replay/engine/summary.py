"""The one result type of a run (:class:`RunResult`), built step by step so a replay of
a long log keeps flat memory, and the run metric of the trigger (:class:`RunMetric`), a
pure function of the recorded history that the record and replay summaries, the audit,
the gate and the comparison all read."""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from replay.config.scenario import Scenario
from replay.stack.model import nominal_step
from replay.stack.trigger import scaled_model_note
from replay.types import F64, EventKind, JsonDict, Observation, StepRecord

#: the events that explain why a step had no features, most telling first in a step
LOSS_EVENTS = (EventKind.FRAME_SIZE, EventKind.BAD_IMAGE, EventKind.MISSING_FRAME,
               EventKind.TRACKER_LOSS)


@dataclass(frozen=True)
class RunMetric:
    """What a run's triggers saved and what a certificate covered.

    ``calls``: the triggers (one VTA call and one OCP each). ``skips``: the triggers whose
    decision applies more than one input open loop (d > 1; a d = 1 trigger skips nothing:
    it is the periodic baseline). ``uncertified_skips``: the skips whose decision carries
    no certificate (``Decision.certified`` false: for ``self`` and ``fixed:K`` (19) failed
    at the chosen d, for ``certified`` and ``event`` no tube certificate was granted); it
    must be 0 for ``certified`` and ``event``. ``certified_steps``: the steps inside a
    certified interval (hold or approach), i.e. whose last trigger at or before them was
    certified; an interval ends at the next trigger, so an ``event`` monitor's early
    trigger ends it there.
    """

    steps: int = 0
    calls: int = 0
    skips: int = 0
    uncertified_skips: int = 0
    certified_steps: int = 0

    @property
    def certified_steps_share(self) -> float:
        """Share of the steps inside a certified interval (NaN for a run without steps)."""
        return self.certified_steps / self.steps if self.steps else float("nan")

    def line(self) -> str:
        """The metric in one line, under its JSON names."""
        return (f"calls {self.calls}, skips {self.skips}, uncertified_skips "
                f"{self.uncertified_skips}, certified_steps_share "
                f"{100 * self.certified_steps_share:.1f} %")

    def to_dict(self) -> JsonDict:
        return {"calls": self.calls, "skips": self.skips,
                "uncertified_skips": self.uncertified_skips,
                "certified_steps": self.certified_steps,
                "certified_steps_share": self.certified_steps_share}


def uncertified_skip(rec: StepRecord) -> bool:
    """Whether the step is a trigger whose decision skips (d > 1) without a certificate."""
    dec = rec.decision
    return rec.triggered and dec is not None and dec.d > 1 and not dec.certified


class MetricTally:
    """Folds step records into a :class:`RunMetric`, one step at a time (O(1) memory)."""

    def __init__(self) -> None:
        self.steps = self.calls = self.skips = self.uncertified_skips = 0
        self.certified_steps = 0
        self._certified = False  # whether the current interval is certified

    def add(self, rec: StepRecord) -> None:
        self.steps += 1
        if rec.triggered:
            dec = rec.decision
            self._certified = dec is not None and dec.certified
            self.calls += 1
            self.skips += 1 if dec is not None and dec.d > 1 else 0
            self.uncertified_skips += 1 if uncertified_skip(rec) else 0
        self.certified_steps += 1 if self._certified else 0

    @property
    def metric(self) -> RunMetric:
        return RunMetric(steps=self.steps, calls=self.calls, skips=self.skips,
                         uncertified_skips=self.uncertified_skips,
                         certified_steps=self.certified_steps)


def run_metric(records: Iterable[StepRecord]) -> RunMetric:
    """The :class:`RunMetric` of a recorded history (its step records in order)."""
    tally = MetricTally()
    for rec in records:
        tally.add(rec)
    return tally.metric


@dataclass
class RunResult:
    """What a run did: counts, compute, convergence. The final errors are the RMS over
    the 8 coordinates of ``s - s*`` [px]: ``final_error_px_truth`` of the true projection
    at the last step (NaN when the plant has no ground truth), ``final_error_px_tracked``
    of the last step whose tracker found every point (NaN when there was none).
    ``max_one_step_residual_px`` is of the true projection, with the input the robot
    received where the plant knows it (else the command).
    ``tracked_steps`` counts the steps whose tracker found at least one point;
    ``first_loss`` is the first event that explains a loss (frame size, decoding, tracker)."""

    steps: int = 0
    tracked_steps: int = 0
    first_loss: str = ""
    vta_calls: int = 0
    vta_calls_ahead: int = 0  # of them made ahead by a reading process (replay.engine.track_ahead)
    mpc_solves: int = 0
    failed_solves: int = 0
    tracker_losses: int = 0
    uncertified: int = 0
    d_hist: dict[int, int] = field(default_factory=dict)
    d_first_hist: dict[int, int] = field(default_factory=dict)
    final_error_px_truth: float = float("nan")
    final_error_px_tracked: float = float("nan")
    max_one_step_residual_px: float = float("nan")
    features_in_image: bool = True
    vta_ms_total: float = 0.0
    vta_ms_ahead: float = 0.0  # of it spent in the reading process (vta_calls_ahead)
    monitor_calls: int = 0  # the event policy's monitor, apart from the VTA
    monitor_ms_total: float = 0.0
    mpc_ms_total: float = 0.0
    decode_ms_total: float = 0.0
    events: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    metric: RunMetric = field(default_factory=RunMetric)

    @property
    def reduction(self) -> float:
        """Trigger reduction against periodic: 1 - VTA calls / steps."""
        return 1.0 - self.vta_calls / self.steps if self.steps else 0.0

    def to_dict(self) -> JsonDict:
        d: JsonDict = {k: v for k, v in self.__dict__.items() if k != "metric"}
        d.update(self.metric.to_dict())
        d["d_hist"] = {str(k): v for k, v in sorted(self.d_hist.items())}
        d["d_first_hist"] = {str(k): v for k, v in sorted(self.d_first_hist.items())}
        d["reduction"] = self.reduction
        return d


class SummaryAccumulator:
    """Updates a :class:`RunResult` from each step; O(1) memory."""

    def __init__(self, sc: Scenario, z_star: F64) -> None:
        self.sc = sc
        self.z_star = z_star
        self.s_star = np.asarray(sc.target.desired_features)
        self.r = RunResult()
        self._prev: tuple[F64, F64] | None = None  # (true features, command) at k-1
        self._last_truth_err: F64 | None = None
        self._last_tracked_err: F64 | None = None
        self._events: Counter[str] = Counter()
        self._metric = MetricTally()
        scaled = scaled_model_note(sc)
        if scaled is not None:
            self.note(scaled)

    def note(self, text: str) -> None:
        self.r.notes.append(text)

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        r = self.r
        r.steps += 1
        self._metric.add(rec)
        if rec.track is not None:
            r.vta_calls += 1
            r.vta_ms_total += rec.track.ms
            if not rec.track.ok:
                r.tracker_losses += 1
            if any(rec.track.valid):
                r.tracked_steps += 1
        if rec.monitor is not None:
            r.monitor_calls += 1
            r.monitor_ms_total += rec.monitor.ms
        if rec.plan is not None:
            r.mpc_solves += 1
            r.mpc_ms_total += rec.plan.solve_ms
            r.failed_solves += 0 if rec.plan.success else 1
        if rec.decision is not None:
            r.d_hist[rec.decision.d] = r.d_hist.get(rec.decision.d, 0) + 1
            r.d_first_hist[rec.decision.d_first] = r.d_first_hist.get(rec.decision.d_first, 0) + 1
            r.uncertified += 0 if rec.decision.certified else 1
        r.decode_ms_total += rec.decode_ms
        for ev in rec.events:
            self._events[str(ev.kind)] += 1
            if not r.first_loss and ev.kind in LOSS_EVENTS:
                r.first_loss = str(ev)
        self._track_truth(rec)

    def _track_truth(self, rec: StepRecord) -> None:
        r = self.r
        if rec.truth is not None:
            s = rec.truth.features
            self._last_truth_err = s - self.s_star
            m = self.sc.mpc
            us, vs = s[0::2].tolist(), s[1::2].tolist()  # (a NaN is outside, as with numpy)
            inside = (all(m.u_bounds[0] <= u <= m.u_bounds[1] for u in us)
                      and all(m.v_bounds[0] <= v <= m.v_bounds[1] for v in vs))
            r.features_in_image = bool(r.features_in_image and inside)
            if self._prev is not None:
                pred = nominal_step(self._prev[0], self._prev[1], self.z_star,
                                    self.sc.camera.focal_px, m.dt)
                res = float(np.linalg.norm(s - pred))
                cur = r.max_one_step_residual_px
                r.max_one_step_residual_px = res if np.isnan(cur) else max(cur, res)
            self._prev = (s, rec.command if rec.received is None else rec.received)
        if rec.track is not None and rec.track.ok:
            self._last_tracked_err = np.asarray(rec.track.features) - self.s_star

    def result(self) -> RunResult:
        if self._last_truth_err is not None:
            self.r.final_error_px_truth = float(np.sqrt(np.mean(self._last_truth_err**2)))
        if self._last_tracked_err is not None:
            self.r.final_error_px_tracked = float(np.sqrt(np.mean(self._last_tracked_err**2)))
        self.r.events = dict(sorted(self._events.items()))
        self.r.metric = self._metric.metric
        return self.r
