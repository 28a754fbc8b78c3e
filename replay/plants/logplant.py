"""The log plant: a recorded run played back step by step, streaming.

The frames come from the log, and the replay's own trigger instants choose which of them
the tracker sees (only those are decoded; decoding is timed apart from the VTA). What the
robot really did is the logged part: ``apply`` returns the logged achieved twist and joint
states whatever the replay commands, and :meth:`recorded_command` gives the input the
robot really received. The logged features, plans and decisions are never inputs: the
plant shows only images, stamps and ground truth (the truth is used for error figures
only, and as the measured depth of the known-depth model, as in the recording).

With ``reader_process`` (the runs choose it: :mod:`replay.runs.cpus`), the steps are
read by a child process (:class:`replay.log.reader_process.ReaderProcess`: records
through a pipe, frames through shared memory); a thread would share the interpreter lock
with the tracker. A frame is then a read-only view, valid until the next step is
observed (a sink that keeps frames must copy them). ``work`` rides along in the reader
process; a :class:`~replay.types.TrackedAhead` it made for a step reaches the engine with
the step's frame (``Observation.tracked_ahead``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np

from replay.engine.plant import Plant
from replay.log import LoggedStep, LogReader
from replay.log.image import describe
from replay.log.reader import decode_step
from replay.log.reader_process import ReaderProcess, StepWork
from replay.types import (
    F64,
    Applied,
    Event,
    EventKind,
    JsonDict,
    Observation,
    StepRecord,
    TrackedAhead,
)


class LogPlant(Plant):
    """Plays a :class:`LogReader`'s steps (see the module docstring)."""

    name = "log"

    def __init__(self, reader: LogReader, reader_process: bool = False,
                 work: StepWork | None = None) -> None:
        self.reader = reader
        self.reader_process = reader_process
        self._child = ReaderProcess(reader, work) if self.reader_process else None
        self._it: Iterator[LoggedStep] = (self._child if self._child is not None
                                          else reader.iter_steps())
        self.current: LoggedStep | None = None
        self._last_t: int | None = None
        self.frames_decoded = 0
        self.decode_failures = 0
        self.first_decode_fault = ""  # why the first frame that did not decode did not

    def close(self) -> None:
        if self._child is not None:  # stops the reading process
            self._child.close()

    def observe(self, k: int, need_image: bool) -> Observation:
        step = next(self._it, None)
        self.current = step
        if step is None:
            return Observation(k=-1, t_ns=0)
        events: list[Event] = []
        if self._last_t is not None and step.t_ns <= self._last_t:
            events.append(Event(EventKind.TIMESTAMP_ORDER, f"step {k} stamped {step.t_ns} ns, "
                                f"not after {self._last_t} ns"))
        self._last_t = step.t_ns
        if step.k != k:
            events.append(Event(EventKind.STEP_GAP,
                                f"expected step {k}, the log has step {step.k}"))
        image = None
        decode_ms = 0.0
        if need_image:
            t0 = time.perf_counter()
            image, why = decode_step(step)
            decode_ms = (time.perf_counter() - t0) * 1e3
            if image is None:
                self.decode_failures += 1
                self.first_decode_fault = self.first_decode_fault or why
                what = describe(step.image_format or "no", step.width, step.height)
                events.append(Event(EventKind.BAD_IMAGE,
                                    f"the {what} frame of step {k} does not decode: {why}"))
            else:
                self.frames_decoded += 1
        rec = step.record
        depths = rec.truth.depths if rec.truth is not None else None
        ahead = step.ahead if image is not None and isinstance(step.ahead, TrackedAhead) else None
        return Observation(k=k, t_ns=step.t_ns, image=image, depths=depths, truth=rec.truth,
                           decode_ms=decode_ms, events=tuple(events), tracked_ahead=ahead)

    @property
    def logged(self) -> StepRecord | None:
        """The logged record of the current step (for comparison only)."""
        return None if self.current is None else self.current.record

    def apply(self, k: int, v: F64) -> Applied:
        rec = self.logged
        return rec.applied if rec is not None and rec.applied is not None else Applied()

    def realised_twists(self, k: int, inputs: F64) -> F64 | None:
        """The recording's realised twists of step k, where its plan began with these
        inputs, as many as it answered for (the same bytes: the question the recorded
        plant answered), or where these are the V = 0 it answered for; None otherwise (a
        log holds no kinematic model to answer another)."""
        rec = self.logged
        mine = np.asarray(inputs, dtype=np.float64)
        n = mine.shape[0] if mine.ndim == 2 else -1
        rest = None if rec is None else rec.realised_rest
        if rest is not None and n == rest.shape[0] and not np.any(mine):  # V = 0: a hold's
            return np.array(rest, dtype=np.float64)
        if rec is None or rec.realised is None or rec.plan is None:
            return None
        if n != rec.realised.shape[0] or mine.tobytes() != rec.plan.inputs[:n].tobytes():
            return None
        return np.array(rec.realised, dtype=np.float64)

    def actuation_map(self, k: int) -> F64 | None:
        """The map the recording's OCP predicted with at step k (None where it logged
        none: the identity)."""
        return self._logged_map("actuation_map")

    def joint_rate_map(self, k: int) -> F64 | None:
        """The joint-rate map the recording's OCP kept at step k (None where none was
        logged)."""
        return self._logged_map("rate_map")

    def _logged_map(self, field: str) -> F64 | None:
        """A copy of the current step's logged map ``field`` of the StepRecord, or None."""
        rec = self.logged
        m = None if rec is None else getattr(rec, field)
        return None if m is None else np.array(m, dtype=np.float64)

    def recorded_command(self, k: int) -> F64 | None:
        rec = self.logged
        return None if rec is None else np.asarray(rec.command)

    def info(self) -> JsonDict:
        return {"plant": self.name, "frames_decoded": self.frames_decoded,
                "decode_failures": self.decode_failures, "reader_process": self.reader_process}
