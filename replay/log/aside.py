"""Reading and writing a log in a second process, for a replay on two CPUs.

A replay's own thread parses every record it reads and serialises every record it writes,
and Python threads share one interpreter lock: on two CPUs a thread reading ahead saves
only what releases the lock (decompression, CRCs). A forked child process has its own.

* :class:`ReadAside` iterates a :class:`~replay.log.reader.LogReader`'s steps read by a
  child: the records come through a pipe, pickled, ``BATCH_READ`` steps at a time (about
  0.1 ms a step here, against 0.4 ms to read and decode them), the frames through a ring
  of ``SLOTS`` shared-memory slots (no copy on this side: a frame is a view of its slot,
  valid until the next step is taken, so a sink that keeps a frame must copy it; a shared
  counter tells the child which slots are free again).
  A ``work`` function may ride along: the child calls it on every step it reads and sends
  its result with the step (a replay tracks the recorded trigger frames there ahead of the
  engine: :mod:`replay.engine.ahead`).
* :class:`WriteAside` is a step writer (``add_step``/``finish``/``abort``, as
  :class:`~replay.log.writer.LogWriter`) whose :class:`LogWriter` runs in a child: the
  writer is built here (a bad path fails here, at once), then the child takes it over and
  gets the records through a pipe, pickled, ``BATCH`` at a time (about 0.1 ms a step
  here, against 0.2 ms to serialise and write them).

Both fork (Linux); the child inherits the open reader or writer and uses nothing else of
the parent. A fault in the child (a corrupt chunk, a full disk) is sent back and raised
here, where inline reading or writing would raise it: by the step that would have read
it, by ``finish``. The child ends with the pipe (the parent's exit or ``close``).
"""

from __future__ import annotations

import contextlib
import mmap
import multiprocessing as mp
import os
import pickle
import struct
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from replay.errors import LogError
from replay.log.reader import LoggedStep, LogReader
from replay.log.writer import LogWriter
from replay.types import StepRecord

#: what a reading child may compute from each step it reads (its result must pickle)
Work = Callable[[LoggedStep], object]

SLOTS = 8  # frames in the shared ring [steps]
BATCH = 32  # records a writing child gets at once [steps]
BATCH_READ = 2  # steps a reading child sends at once
#: bytes a slot holds (a 1920x1080 BGR frame fits; a larger one goes through the pipe);
#: the ring is anonymous shared memory, and a slot's pages are used only as far as written
SLOT_BYTES = 8 << 20


def available() -> bool:
    """True where this process may fork a child: a platform with ``fork`` (Linux, macOS),
    and not a daemonic process (a multiprocessing or Dask worker may have no children)."""
    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


def _fork() -> Any:
    return mp.get_context("fork")


PIPE_BYTES = 1 << 20  # a pipe's buffer where Linux lets us grow it (the default: 64 kB)


def _roomy(conn: Connection) -> None:
    """Grow the buffer of the pipe behind ``conn`` to ``PIPE_BYTES`` (Linux; elsewhere, or
    past ``/proc/sys/fs/pipe-max-size``, it stays as it is): a batch of records then goes
    in without waiting for the child to read the previous one."""
    try:
        import fcntl  # Unix only: the module imports everywhere, a child forks on Unix
    except ImportError:
        return
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)


def _yield_to_parent() -> None:
    """Lower the child's priority (nice 10): when the engine and both children want a CPU,
    the scheduler gives the engine's thread most of it (a child is ahead or behind by
    its buffers, never in the engine's way)."""
    with contextlib.suppress(OSError):  # a platform that does not let us: no matter
        os.nice(10)


def _send(conn: Connection, obj: object) -> None:
    """``obj`` pickled through the pipe ``conn``."""
    conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _send_fault(conn: Connection, err: BaseException, path: Path) -> None:
    """A child's fault for the parent to raise: ``err`` itself, or a :class:`LogError`
    naming ``path`` and ``err`` where it does not pickle; nothing if the parent is gone."""
    with contextlib.suppress(BrokenPipeError):
        try:
            _send(conn, err)
        except (pickle.PicklingError, TypeError, AttributeError):
            _send(conn, LogError(f"{path}: {type(err).__name__}: {err}"))


def _stop(proc: Any, timeout: float) -> None:
    """Wait ``timeout`` [s] for a child to end, then end it."""
    proc.join(timeout=timeout)
    if proc.is_alive():
        proc.terminate()
        proc.join()


_COUNT = struct.Struct("<q")  # the ring's header: frames released, then the stop flag
HEAD = 64  # bytes before the first slot


def _wait_for_slot(ring: mmap.mmap, used: int) -> bool:
    """Wait until the parent has released frame ``used - SLOTS`` (its slot is then free);
    False if the parent asks the child to stop."""
    while used - _COUNT.unpack_from(ring, 0)[0] >= SLOTS:
        if _COUNT.unpack_from(ring, 8)[0]:
            return False
        time.sleep(0.001)  # the child is 7 frames (over 10 ms) ahead: no hurry
    return True


def _run_work(work: Work | None, st: LoggedStep) -> object:
    """``work(st)``, or None without work or where it raises (the parent then does what
    the work would have done, and meets the fault itself if there is one)."""
    if work is None:
        return None
    try:
        return work(st)
    except Exception:
        return None


def _read_child(reader: LogReader, out: Connection, ring: mmap.mmap, slot: int,
                work: Work | None) -> None:
    """The reading child: every step, its frame in the next slot (when it fits), and
    what ``work`` makes of it."""
    _yield_to_parent()
    used = 0
    batch: list[tuple[Any, ...]] = []
    try:
        for st in reader.iter_steps():
            ahead = _run_work(work, st)
            data = st.image_bytes
            where: int | bytes | None = None
            if data is not None:
                n = len(data)
                if n <= slot:
                    if not _wait_for_slot(ring, used):
                        return
                    i = used % SLOTS
                    ring[HEAD + i * slot:HEAD + i * slot + n] = data
                    where = i
                    used += 1
                else:
                    where = bytes(data)
            batch.append((st.k, st.t_ns, where, 0 if data is None else len(data),
                          st.image_format, st.width, st.height, st.record, ahead))
            if len(batch) >= BATCH_READ:
                _send(out, batch)
                batch = []
        if batch:
            _send(out, batch)
        _send(out, None)
    except (BrokenPipeError, EOFError):
        return  # the parent is done with us
    except BaseException as err:  # raised in the parent, after the steps read before it
        with contextlib.suppress(BrokenPipeError):
            if batch:
                _send(out, batch)
        _send_fault(out, err, reader.path)


class ReadAside:
    """The steps of ``reader``, read by a child process (module docstring); with ``work``,
    each step's :attr:`LoggedStep.ahead` is ``work(step)``, computed by the child (None
    where it raises)."""

    def __init__(self, reader: LogReader, work: Work | None = None) -> None:
        ctx = _fork()
        self.slot = SLOT_BYTES
        self._ring = mmap.mmap(-1, HEAD + self.slot * SLOTS)
        self._view = memoryview(self._ring)
        self._released = 0  # frames given back to the child (the ring's first counter)
        self._held: int | None = None
        recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_read_child, args=(reader, send, self._ring,
                                                             self.slot, work),
                                   daemon=True, name="stibvs-read-aside")
        self._proc.start()
        send.close()
        self._conn = recv
        self._done = False
        self._ready: list[tuple[Any, ...]] = []

    def __iter__(self) -> Iterator[LoggedStep]:
        return self

    def __next__(self) -> LoggedStep:
        if self._held is not None:  # the previous step's frame is no longer used
            self._released += 1
            _COUNT.pack_into(self._ring, 0, self._released)
            self._held = None
        if not self._ready:
            if self._done:
                raise StopIteration
            item = pickle.loads(self._conn.recv_bytes())
            if item is None or isinstance(item, BaseException):
                self.close()
                if item is None:
                    raise StopIteration
                raise item
            self._ready = item[::-1]
        k, t_ns, where, n, fmt, width, height, record, ahead = self._ready.pop()
        data: memoryview | bytes | None = None
        if isinstance(where, int):
            data = self._view[HEAD + where * self.slot:HEAD + where * self.slot + n].toreadonly()
            self._held = where
        elif isinstance(where, bytes):
            data = where
        return LoggedStep(k, t_ns, data, fmt, width, height, record, ahead)

    @property
    def running(self) -> bool:
        """True while the reading process runs."""
        return bool(self._proc.is_alive())

    def close(self) -> None:
        """Stop the child (it may be reading ahead)."""
        if self._done:
            return
        self._done = True
        self._conn.close()
        _COUNT.pack_into(self._ring, 8, 1)  # a child waiting for a slot stops
        _stop(self._proc, 2.0)


def _write_child(writer: LogWriter, inbox: Connection, outbox: Connection) -> None:
    """The writing child: records until ``finish`` or ``abort`` (or the pipe's end)."""
    _yield_to_parent()
    try:
        while True:
            item = pickle.loads(inbox.recv_bytes())
            if item == "finish":
                _send(outbox, writer.finish())
                return
            if item == "abort":
                writer.abort()
                _send(outbox, None)
                return
            for rec in item:
                writer.add_step(rec, None)
    except EOFError:  # the parent ended without finish: leave the .partial, as a kill
        writer.abort()
    except BaseException as err:  # raised in the parent by finish
        writer.abort()
        _send_fault(outbox, err, writer.path)


class WriteAside:
    """``writer``'s steps written by a child process (module docstring). ``writer`` must
    not be used here afterwards."""

    def __init__(self, writer: LogWriter) -> None:
        ctx = _fork()
        self.path = writer.path
        recv_in, self._send = ctx.Pipe(duplex=False)
        _roomy(self._send)
        self._recv, send_out = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_write_child, args=(writer, recv_in, send_out),
                                   daemon=True, name="stibvs-write-aside")
        self._proc.start()
        recv_in.close()
        send_out.close()
        self._closed = False
        self._batch: list[StepRecord] = []

    def _check(self) -> None:
        """Raise a fault the child has sent already (without waiting)."""
        if not self._recv.closed and self._recv.poll():
            try:
                item = pickle.loads(self._recv.recv_bytes())
            except EOFError:  # the child ended without a word
                return
            self._end()
            if isinstance(item, BaseException):
                raise item

    def add_step(self, rec: StepRecord, image: NDArray[np.uint8] | None = None) -> None:
        """Send one step to the child (a trace's: ``image`` must be None)."""
        if image is not None:
            raise LogError(f"{self.path}: a trace written aside carries no frames")
        self._batch.append(rec)
        if len(self._batch) >= BATCH:
            self._flush()

    def _flush(self) -> None:
        """Send the batched records (one pickle and one write for ``BATCH`` steps)."""
        self._check()
        batch, self._batch = self._batch, []
        try:
            _send(self._send, batch)
        except BrokenPipeError:
            self._check()
            raise LogError(f"{self.path}: the writing process ended") from None

    def _ask(self, what: str) -> object:
        if self._closed:
            raise LogError(f"{self.path}: finish after finish/abort")
        if self._batch:
            self._flush()
        try:
            _send(self._send, what)
            item = pickle.loads(self._recv.recv_bytes())
        except (BrokenPipeError, EOFError):
            if not self._closed:
                self._check()  # the child's own fault, if it sent one before it ended
            self._end()
            raise LogError(f"{self.path}: the writing process ended") from None
        self._end()
        if isinstance(item, BaseException):
            raise item
        return item

    def finish(self) -> Path:
        """Finish the log in the child (:meth:`LogWriter.finish`); its path."""
        out = self._ask("finish")
        if not isinstance(out, Path):
            raise LogError(f"{self.path}: the writing process returned {out!r}")
        return out

    def abort(self) -> None:
        """Abort the log in the child (:meth:`LogWriter.abort`): the records not sent yet
        are dropped, and a fault of the child is not raised (an abort follows another
        error, which is the one to see)."""
        self._batch = []
        if not self._closed:
            with contextlib.suppress(LogError, OSError):
                self._ask("abort")

    def _end(self) -> None:
        self._closed = True
        self._send.close()
        _stop(self._proc, 10.0)
