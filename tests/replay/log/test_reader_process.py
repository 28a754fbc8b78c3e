"""Reading in a second process (replay/log/reader_process.py): the same steps as inline (with a
smaller ring too), arrays through the pipe bit for bit, a fault in the child raised here,
and the child gone after ``close`` even when it was reading ahead."""

from __future__ import annotations

import pickle
from collections.abc import Callable
from itertools import islice
from pathlib import Path

import pytest

from replay.errors import LogError
from replay.log import LoggedStep, LogReader, open_log
from replay.log.reader_process import ReaderProcess, can_fork
from replay.types import StepRecord

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"

pytestmark = pytest.mark.skipif(not can_fork(), reason="no fork on this platform")


def same(a: StepRecord, b: StepRecord) -> bool:
    """The same record, arrays included (bit for bit: the pickles are equal)."""
    return pickle.dumps(a) == pickle.dumps(b)


def test_read_aside_gives_the_inline_steps() -> None:
    reader = open_log(REF)
    inline = list(reader.iter_steps())
    aside = ReaderProcess(reader)
    got = []
    for st in aside:  # a frame is valid until the next step: compare it now
        want = inline[len(got)]
        assert (st.k, st.t_ns, st.image_format, st.width, st.height) == (
            want.k, want.t_ns, want.image_format, want.width, want.height)
        assert st.image_bytes is not None and want.image_bytes is not None
        assert bytes(st.image_bytes) == bytes(want.image_bytes)
        assert same(st.record, want.record)
        got.append(st.k)
    assert got == [st.k for st in inline] and len(got) == reader.steps


def test_a_ring_that_cannot_be_mapped_whole_is_smaller(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the ring of ``RING_BYTES`` cannot be mapped (a strict overcommit limit), the
    reader has ``SMALL_RING`` and gives the same steps."""
    import mmap

    import replay.log.reader_process as rp

    real = mmap.mmap

    def strict(fileno: int, length: int) -> mmap.mmap:
        if length > rp.HEAD + rp.SMALL_RING:
            raise OSError(12, "Cannot allocate memory")
        return real(fileno, length)

    monkeypatch.setattr(mmap, "mmap", strict)
    reader = open_log(REF)
    inline = [(st.k, bytes(st.image_bytes or b"")) for st in islice(reader.iter_steps(), 20)]
    aside = ReaderProcess(reader)
    assert aside.ring_bytes == rp.SMALL_RING < rp.RING_BYTES
    got = [(st.k, bytes(st.image_bytes or b"")) for st in islice(aside, 20)]
    aside.close()
    assert got == inline


def test_arrays_cross_the_pipe_bit_for_bit() -> None:
    """:func:`_reduce_array`'s pickle: the same values, dtype, shape and order, writable;
    arrays it does not take (objects, strided views) as numpy pickles them."""
    import io

    import numpy as np

    import replay.log.reader_process as rp

    rng = np.random.default_rng(3)
    arrays = [rng.standard_normal((7, 8)), np.asfortranarray(rng.standard_normal((3, 4))),
              np.array(np.nan), np.array([1, -2], dtype=">i4"), np.zeros((0, 6)),
              rng.standard_normal((6, 6))[:, ::2], np.array([None, "a"], dtype=object),
              np.array([True, False])]
    out = io.BytesIO()
    pickler = pickle.Pickler(out, protocol=pickle.HIGHEST_PROTOCOL)
    pickler.dispatch_table = rp._TABLE
    pickler.dump(arrays)
    back = pickle.loads(out.getvalue())
    for a, b in zip(arrays, back, strict=True):
        assert (a.dtype, a.shape) == (b.dtype, b.shape)
        if a.dtype.hasobject:
            assert a.tolist() == b.tolist()
        else:
            assert a.tobytes() == b.tobytes() and pickle.dumps(a) == pickle.dumps(b)
        assert b.flags.writeable


def _work(st: LoggedStep) -> object:
    """A work made in the child: the step's k and its frame's length, or a fault."""
    if st.k == 3:
        raise RuntimeError("a fault in the work")
    return (st.k, len(st.image_bytes or b""))


def test_read_aside_carries_what_its_work_made_of_each_step() -> None:
    reader = open_log(REF)
    want = [(st.k, len(st.image_bytes or b"")) for st in islice(reader.iter_steps(), 6)]
    aside = ReaderProcess(reader, work=_work)
    got = [st.ahead for st in islice(aside, 6)]
    aside.close()
    assert got == [None if k == 3 else (k, n) for k, n in want]  # a fault: nothing made
    assert all(st.ahead is None for st in islice(reader.iter_steps(), 3))  # inline: none


def test_a_frame_larger_than_a_quarter_of_the_ring_comes_through_the_pipe(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import replay.log.reader_process as rp

    monkeypatch.setattr(rp, "RING_BYTES", 4096)  # every frame of the log is larger than 1 kB
    reader = open_log(REF)
    inline = list(islice(reader.iter_steps(), 12))
    aside = ReaderProcess(reader)
    got = list(islice(aside, 12))
    aside.close()
    assert all(isinstance(st.image_bytes, bytes) for st in got)
    assert [bytes(st.image_bytes or b"") for st in got] == [
        bytes(st.image_bytes or b"") for st in inline]


def test_read_aside_raises_a_corrupt_chunk_where_inline_reading_does(
        flipped_after_open: Callable[[Path], tuple[Path, LogReader]]) -> None:
    _, reader = flipped_after_open(REF)
    before: list[int] = []
    with pytest.raises(LogError) as inline:
        before.extend(st.k for st in reader.iter_steps())
    got: list[int] = []
    with pytest.raises(LogError) as err:
        got.extend(st.k for st in ReaderProcess(reader))
    assert str(err.value) == str(inline.value)
    assert got == before  # every step read before the fault, then the fault


def test_frames_wrap_around_a_small_ring_and_wait_for_room(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A ring of a few frames: each frame starts where the previous one ended, or at the
    ring's beginning when it would cross the end; the child waits until the parent has
    released the bytes it reuses, so every frame arrives whole."""
    import replay.log.reader_process as rp

    reader = open_log(REF)
    inline = [bytes(st.image_bytes or b"") for st in islice(reader.iter_steps(), 40)]
    size = max(len(b) for b in inline)
    monkeypatch.setattr(rp, "RING_BYTES", 4 * size + 7)  # no multiple of a frame's length
    aside = ReaderProcess(reader)
    got = []
    for st in islice(aside, 40):
        assert isinstance(st.image_bytes, memoryview)  # from the ring, not the pipe
        got.append(bytes(st.image_bytes))
    aside.close()
    assert got == inline


def test_close_stops_a_child_reading_ahead() -> None:
    aside = ReaderProcess(open_log(REF))
    assert [st.k for st in islice(aside, 3)] == [0, 1, 2]
    aside.close()
    assert not aside.running


def _can_fork_in_a_daemon(q: object) -> None:
    q.put(can_fork())  # type: ignore[attr-defined]


def test_a_daemonic_worker_reads_inline() -> None:
    """A multiprocessing (or Dask) worker may not fork: the log plant then reads inline."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    q = ctx.Queue()
    proc = ctx.Process(target=_can_fork_in_a_daemon, args=(q,), daemon=True)
    proc.start()
    assert q.get(timeout=30) is False
    proc.join()
