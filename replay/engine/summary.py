"""The one result type of a run (:class:`RunResult`), built step by step so a replay of
a long log keeps flat memory."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from replay.config.scenario import Scenario
from replay.stack.model import nominal_step
from replay.stack.trigger import scaled_model_note
from replay.types import F64, EventKind, JsonDict, Observation, StepRecord

#: the events that explain why a step had no features, most telling first in a step
LOSS_EVENTS = (EventKind.FRAME_SIZE, EventKind.BAD_IMAGE, EventKind.MISSING_FRAME,
               EventKind.TRACKER_LOSS)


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

    @property
    def reduction(self) -> float:
        """Trigger reduction against periodic: 1 - VTA calls / steps."""
        return 1.0 - self.vta_calls / self.steps if self.steps else 0.0

    def to_dict(self) -> JsonDict:
        d: JsonDict = dict(self.__dict__)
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
        scaled = scaled_model_note(sc)
        if scaled is not None:
            self.note(scaled)

    def note(self, text: str) -> None:
        self.r.notes.append(text)

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        r = self.r
        r.steps += 1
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
        return self.r
