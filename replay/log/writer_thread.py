"""The writer thread: a :class:`~replay.log.writer.LogWriter` fed from a second thread.

The recorder hands each step to :meth:`WriterThread.add_step`, which queues it and returns
at once; a worker thread converts the frame, serialises the messages and writes them, in
order, while the caller renders the next frame (OpenCV, zstd and the file write release
the GIL, and so does PyBullet's renderer while llvmpipe draws). The queue is bounded
(``depth`` steps), so a slow disk slows the recording instead of filling the memory.

The records and frames handed over must not change afterwards (the engine's are frozen
and every frame is a new array). A write error stops the writing: it is raised by the next
:meth:`~WriterThread.add_step` or by :meth:`~WriterThread.finish`, and the partial file is
left as a killed writer would leave it (readable up to its last complete chunk).
"""

from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from replay.log.writer import LogWriter
from replay.types import StepRecord

#: a queued step (None: no more steps)
Item = tuple[StepRecord, NDArray[np.uint8] | None] | None
DEPTH = 8  # steps queued at most [steps]


class WriterThread:
    """Writes the steps given to :meth:`add_step` to ``writer`` in a worker thread."""

    def __init__(self, writer: LogWriter, depth: int = DEPTH) -> None:
        self.writer = writer
        self._q: queue.Queue[Item] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        #: wall time [ms] of each step's write (frame conversion included), in order
        self.write_ms: list[float] = []
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name="stibvs-writer")
        self._thread.start()

    @property
    def encode_ms_total(self) -> float:
        """The writer's frame encode time so far [ms] (complete after :meth:`finish`)."""
        return self.writer.encode_ms_total

    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            if self._error is not None:
                continue  # drain, so that the producer never blocks on a dead writer
            t0 = time.perf_counter()
            try:
                self.writer.add_step(*item)
            except BaseException as err:  # raised in the producer's thread
                self._error = err
            self.write_ms.append((time.perf_counter() - t0) * 1e3)

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def add_step(self, rec: StepRecord, image: NDArray[np.uint8] | None = None) -> None:
        """Queue one step (waits while ``depth`` steps are queued); raises the error of an
        earlier step's write, if any."""
        self._raise()
        self._q.put((rec, image))

    def _stop(self) -> None:
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()

    def finish(self) -> Path:
        """Write what is queued, then finish the log (:meth:`LogWriter.finish`)."""
        self._stop()
        if self._error is not None:
            self.writer.abort()
            raise self._error
        return self.writer.finish()

    def abort(self) -> None:
        """Write what is queued, then abort the log (:meth:`LogWriter.abort`)."""
        self._stop()
        self.writer.abort()
