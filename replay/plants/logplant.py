"""The log plant: a recorded run played back step by step, streaming.

The frames come from the log, and the replay's own trigger instants choose which of them
the tracker sees (only those are decoded; decoding is timed apart from the VTA). What the
robot really did is the logged part: ``apply`` returns the logged achieved twist and joint
states whatever the replay commands, and :meth:`recorded_command` gives the input the
robot really received. The logged features, plans and decisions are never inputs: the
plant shows only images, stamps and ground truth (the truth is used for error figures
only, and as the measured depth of the known-depth model, as in the recording).

With ``ahead`` (off by default; ``STIBVS_DECODE_AHEAD=1`` turns it on when the process may
use two CPUs), a second thread reads and decodes the steps a few ahead of the engine
(zstd, CRC and OpenCV release the GIL): every frame is then decoded there, and the engine
takes the ones it needs. It is off by default because it is slower: on the 640x480
periodic paper log, two CPUs with it replay at 31.6x real time against 39.8x on one CPU
without it (measured 2026-12-15, quiet machine): the thread's record parsing is Python
and contends with the tracker for the GIL (the tracker then takes 1.45 instead of 0.93 ms
a step).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from replay.engine.plant import Plant
from replay.log import LoggedStep, LogReader, decode_image
from replay.log.image import describe
from replay.types import F64, Applied, Event, EventKind, JsonDict, Observation, StepRecord

#: a step as read, with its frame decoded ahead (None when not decoded) and the decode [ms]
Ahead = tuple[LoggedStep, NDArray[np.uint8] | None, float]
AHEAD_STEPS = 16  # how far the second thread reads ahead [steps]


def two_cpus() -> bool:
    """True when this process may run on two CPUs or more."""
    return len(os.sched_getaffinity(0)) >= 2


def ahead_default() -> bool:
    """Decode ahead? Only with ``STIBVS_DECODE_AHEAD=1`` and two CPUs (module docstring)."""
    return os.environ.get("STIBVS_DECODE_AHEAD", "") == "1" and two_cpus()


class DecodeAhead:
    """Reads and decodes a log's steps in a second thread, up to ``depth`` steps ahead;
    iterating yields them in order (a read error is raised in the consumer)."""

    def __init__(self, reader: LogReader, depth: int = AHEAD_STEPS) -> None:
        self._q: queue.Queue[Ahead | BaseException | None] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._run, args=(reader,), daemon=True,
                                        name="stibvs-decode-ahead")
        self._thread.start()

    def _put(self, item: Ahead | BaseException | None) -> bool:
        while not self._stop.is_set():
            try:
                self._q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, reader: LogReader) -> None:
        try:
            for step in reader.iter_steps():
                t0 = time.perf_counter()
                image = decode_image(step) if step.image_bytes else None
                if not self._put((step, image, (time.perf_counter() - t0) * 1e3)):
                    return
            self._put(None)
        except BaseException as err:  # handed to the consumer, raised there
            self._put(err)

    def __iter__(self) -> DecodeAhead:
        return self

    def __next__(self) -> Ahead:
        if self._done:
            raise StopIteration
        item = self._q.get()
        if item is None or isinstance(item, BaseException):
            self._done = True
            if item is None:
                raise StopIteration
            raise item
        return item

    def close(self) -> None:
        """Stop the thread (it ends within 0.1 s)."""
        self._stop.set()


def _inline(reader: LogReader) -> Iterator[Ahead]:
    for step in reader.iter_steps():
        yield step, None, 0.0


class LogPlant(Plant):
    """Plays a :class:`LogReader`'s steps (see the module docstring)."""

    name = "log"

    def __init__(self, reader: LogReader, ahead: bool | None = None) -> None:
        self.reader = reader
        self.ahead = ahead_default() if ahead is None else ahead
        self._ahead = DecodeAhead(reader) if self.ahead else None
        self._it: Iterator[Ahead] = self._ahead if self._ahead is not None else _inline(reader)
        self.current: LoggedStep | None = None
        self._last_t: int | None = None
        self.frames_decoded = 0
        self.decode_failures = 0

    def close(self) -> None:
        if self._ahead is not None:
            self._ahead.close()

    def observe(self, k: int, need_image: bool) -> Observation:
        got = next(self._it, None)
        step = got[0] if got is not None else None
        self.current = step
        if got is None or step is None:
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
            if self._ahead is not None:  # decoded in the second thread
                image, decode_ms = got[1], got[2]
            else:
                t0 = time.perf_counter()
                image = decode_image(step)
                decode_ms = (time.perf_counter() - t0) * 1e3
            if image is None:
                self.decode_failures += 1
                what = describe(step.image_format or "no", step.width, step.height)
                events.append(Event(EventKind.BAD_IMAGE,
                                    f"the {what} frame of step {k} does not decode"))
            else:
                self.frames_decoded += 1
        rec = step.record
        depths = rec.truth.depths if rec.truth is not None else None
        return Observation(k=k, t_ns=step.t_ns, image=image, depths=depths, truth=rec.truth,
                           decode_ms=decode_ms, events=tuple(events))

    @property
    def logged(self) -> StepRecord | None:
        """The logged record of the current step (for comparison only)."""
        return None if self.current is None else self.current.record

    def apply(self, k: int, v: F64) -> Applied:
        rec = self.logged
        return rec.applied if rec is not None and rec.applied is not None else Applied()

    def recorded_command(self, k: int) -> F64 | None:
        rec = self.logged
        return None if rec is None else np.asarray(rec.command)

    def info(self) -> JsonDict:
        return {"plant": self.name, "frames_decoded": self.frames_decoded,
                "decode_failures": self.decode_failures, "decode_ahead": self.ahead}
