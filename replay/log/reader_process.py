"""Reading a log in a child process, for a replay on two CPUs.

A replay's own thread parses every record it reads, and Python threads share one
interpreter lock: a thread reading ahead gains only what releases the lock
(decompression, CRCs). A forked child process has its own interpreter.

:class:`ReaderProcess` iterates a :class:`~replay.log.reader.LogReader`'s steps read by a
child: the records come through a pipe, pickled (arrays as their bytes:
:func:`_reduce_array`), ``BATCH_READ`` steps at a time, the frames through a byte ring of
``RING_BYTES`` of shared memory (no copy on this side: a frame is a view of the ring,
valid until the next step is taken, so a sink that keeps a frame must copy it; a shared
counter tells the child how far the ring is free again). A ``work`` function may ride
along: the child calls it on every step it reads and sends its result with the step (a
replay tracks the recorded trigger frames there ahead of the engine:
:mod:`replay.engine.track_ahead`).

The ring is deep so that the child reads and tracks far ahead while the engine spends
slow steps (the fallback solves of a saturated approach, a dozen steps of reading each),
and the engine finds its steps ready later, where its own steps are cheaper than the
child's (near the goal); a ring of a few dozen frames would make the engine wait for the
child at every such step. The ring's bytes, not a count of slots, bound the lead, so
frames of any size share it (a few hundred raw 640x480 frames, thousands of JPEG ones),
and so does the pipe (``PIPE_BYTES``: a few hundred steps' records). The replay's trace
is written in the engine's process, not in a third one: a writer process would share the
second CPU with the reader.

The child inherits the open reader and uses nothing else of the parent. A fault in the
child (a corrupt chunk) is sent back and raised here, where inline reading would raise it:
by the step that would have read it. The child ends with the pipe (the parent's exit or
``close``).
"""

from __future__ import annotations

import contextlib
import copyreg
import io
import mmap
import multiprocessing as mp
import os
import pickle
import struct
import time
from collections.abc import Callable, Iterator
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import NDArray

from replay.errors import LogError
from replay.log.reader import LoggedStep, LogReader
from replay.types import StepRecord

#: what a reading child may compute from each step it reads (its result must pickle)
StepWork = Callable[[LoggedStep], object]

#: one step as the child sends it: k, t_ns, where the frame is (its offset in the ring,
#: its bytes, or None without one), its length [bytes], the ring's bytes used up to its
#: end, format, width, height [px], record, work result
Sent = tuple[int, int, int | bytes | None, int, int, str, int, int, StepRecord, object]

#: the shared ring [bytes] (module docstring): anonymous shared memory, whose pages are
#: used only as far as written (about 400 frames of 640x480 BGR; a frame larger than a
#: quarter of the ring goes through the pipe); ``SMALL_RING`` where a strict overcommit
#: limit refuses it
RING_BYTES = 128 << 20
SMALL_RING = 32 << 20
BATCH_READ = 2  # steps a reading child sends at once


def can_fork() -> bool:
    """True where this process may fork a child: a platform with ``fork`` (Linux, macOS),
    and not a daemonic process (a multiprocessing or Dask worker may have no children)."""
    return "fork" in mp.get_all_start_methods() and not mp.current_process().daemon


PIPE_BYTES = 1 << 20  # a pipe's buffer where Linux lets us grow it (the default: 64 kB)


def _roomy(conn: Connection) -> None:
    """Grow the buffer of the pipe behind ``conn`` to ``PIPE_BYTES`` (Linux; elsewhere, or
    past ``/proc/sys/fs/pipe-max-size``, it stays as it is): the child's records then go in
    without waiting for the parent to read the previous ones."""
    try:
        import fcntl  # Unix only: the module imports everywhere, a child forks on Unix
    except ImportError:
        return
    with contextlib.suppress(OSError, ValueError, AttributeError):
        fcntl.fcntl(conn.fileno(), getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_BYTES)


def _yield_to_parent() -> None:
    """Lower the child's priority (nice 10): when the engine and the child want the same
    CPU, the scheduler gives the engine's thread most of it (the child is ahead by
    its buffers, never in the engine's way)."""
    with contextlib.suppress(OSError):  # a platform that does not let us: no matter
        os.nice(10)


#: what pickle makes of an object: a function and the arguments that rebuild it
Reduced = tuple[Callable[..., object], tuple[object, ...]]


def _array(data: bytearray, dtype: str, shape: tuple[int, ...]) -> NDArray[np.generic]:
    """An array of ``data``'s bytes (the pickle of :func:`_reduce_array`; writable, as an
    array numpy unpickles)."""
    return np.frombuffer(data, dtype).reshape(shape)


def _reduce_array(a: NDArray[np.generic]) -> Reduced:
    """A contiguous array of numbers pickled as its bytes, dtype and shape (the same bits,
    faster to pickle and unpickle than numpy's own reduction); other arrays as numpy
    pickles them."""
    if a.dtype.hasobject or not a.flags.c_contiguous:
        # an ndarray reduces to a tuple, never to a global's name
        return cast(Reduced, a.__reduce_ex__(pickle.HIGHEST_PROTOCOL))
    return _array, (bytearray(a.tobytes()), a.dtype.str, a.shape)


_TABLE = copyreg.dispatch_table.copy()
_TABLE[np.ndarray] = _reduce_array


def _send(conn: Connection, obj: object) -> None:
    """``obj`` pickled through the pipe ``conn`` (arrays by :func:`_reduce_array`)."""
    out = io.BytesIO()
    pickler = pickle.Pickler(out, protocol=pickle.HIGHEST_PROTOCOL)
    pickler.dispatch_table = _TABLE
    pickler.dump(obj)
    conn.send_bytes(out.getbuffer())


def _send_fault(conn: Connection, err: BaseException, path: Path) -> None:
    """A child's fault for the parent to raise: ``err`` itself, or a :class:`LogError`
    naming ``path`` and ``err`` where it does not pickle; nothing if the parent is gone."""
    with contextlib.suppress(BrokenPipeError):
        try:
            _send(conn, err)
        except (pickle.PicklingError, TypeError, AttributeError):
            _send(conn, LogError(f"{path}: {type(err).__name__}: {err}"))


def _stop(proc: BaseProcess, timeout: float) -> None:
    """Wait ``timeout`` [s] for a child to end, then end it."""
    proc.join(timeout=timeout)
    if proc.is_alive():
        proc.terminate()
        proc.join()


_COUNT = struct.Struct("<q")  # the ring's header: bytes released, then the stop flag
HEAD = 64  # bytes before the ring's first byte


def _wait_for_room(ring: mmap.mmap, end: int, size: int) -> bool:
    """Wait until the parent has released the ring up to ``end - size`` bytes (the bytes up
    to ``end`` are then free); False if the parent asks the child to stop."""
    while end - _COUNT.unpack_from(ring, 0)[0] > size:
        if _COUNT.unpack_from(ring, 8)[0]:
            return False
        time.sleep(0.001)  # the child is a whole ring ahead: no hurry
    return True


class _RingWriter:
    """The child's side of the ring: where the next frame goes (``used``: bytes handed out,
    a frame that would cross the ring's end starts at its beginning)."""

    def __init__(self, ring: mmap.mmap, size: int) -> None:
        self.ring, self.size, self.used = ring, size, 0

    def put(self, data: memoryview | bytes) -> tuple[int, int] | None:
        """``data`` copied into the ring: its offset and the bytes used up to its end; None
        when the parent asks the child to stop."""
        n, pos = len(data), self.used % self.size
        start = self.used if pos + n <= self.size else self.used + self.size - pos
        if not _wait_for_room(self.ring, start + n, self.size):
            return None
        off = start % self.size
        self.ring[HEAD + off:HEAD + off + n] = data
        self.used = start + n
        return off, self.used


def _run_work(work: StepWork | None, st: LoggedStep) -> object:
    """``work(st)``, or None without work or where it raises (the parent then does what
    the work would have done, and meets the fault itself if there is one)."""
    if work is None:
        return None
    try:
        return work(st)
    except Exception:
        return None


def _read_child(reader: LogReader, out: Connection, ring: mmap.mmap, size: int,
                work: StepWork | None) -> None:
    """The reading child: every step, its frame in the ring (when it fits), and what
    ``work`` makes of it."""
    _yield_to_parent()
    frames = _RingWriter(ring, size)
    batch: list[Sent] = []
    try:
        for st in reader.iter_steps():
            ahead = _run_work(work, st)
            data = st.image_bytes
            where: int | bytes | None = None
            if data is not None and len(data) <= size // 4:
                put = frames.put(data)
                if put is None:
                    return
                where = put[0]
            elif data is not None:
                where = bytes(data)
            batch.append((st.k, st.t_ns, where, 0 if data is None else len(data),
                          frames.used, st.image_format, st.width, st.height, st.record,
                          ahead))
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


class ReaderProcess:
    """The steps of ``reader``, read by a child process (module docstring); with ``work``,
    each step's :attr:`LoggedStep.ahead` is ``work(step)``, computed by the child (None
    where it raises)."""

    def __init__(self, reader: LogReader, work: StepWork | None = None) -> None:
        ctx = mp.get_context("fork")
        #: the ring's size [bytes]
        self.ring_bytes = RING_BYTES
        try:
            self._ring = mmap.mmap(-1, HEAD + self.ring_bytes)
        except OSError:  # a strict overcommit limit: a smaller ring
            self.ring_bytes = SMALL_RING
            self._ring = mmap.mmap(-1, HEAD + self.ring_bytes)
        self._view = memoryview(self._ring)
        self._held: int | None = None  # the ring's bytes used up to the frame now held
        recv, send = ctx.Pipe(duplex=False)
        _roomy(send)  # the records of a dozen steps ahead go in without waiting
        self._proc = ctx.Process(target=_read_child, args=(reader, send, self._ring,
                                                             self.ring_bytes, work),
                                   daemon=True, name="stibvs-reader")
        self._proc.start()
        send.close()
        self._conn = recv
        self._done = False
        self._ready: list[Sent] = []

    def __iter__(self) -> Iterator[LoggedStep]:
        return self

    def __next__(self) -> LoggedStep:
        if self._held is not None:  # the previous step's frame is no longer used
            _COUNT.pack_into(self._ring, 0, self._held)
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
        k, t_ns, where, n, used, fmt, width, height, record, ahead = self._ready.pop()
        data: memoryview | bytes | None = None
        if isinstance(where, int):
            data = self._view[HEAD + where:HEAD + where + n].toreadonly()
            self._held = used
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
