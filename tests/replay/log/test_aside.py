"""Reading and writing in a second process (replay/log/aside.py): the same steps and the
same messages as inline, a fault in the child raised here, and the child gone after
``close`` even when it was reading ahead."""

from __future__ import annotations

import pickle
from collections.abc import Callable
from itertools import islice
from pathlib import Path

import pytest
from mcap.reader import make_reader

from replay.errors import LogError
from replay.log import LoggedStep, LogReader, LogWriter, open_log
from replay.log.aside import ReadAside, WriteAside, available
from replay.types import StepRecord

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-320.mcap"
STEPS = 40

pytestmark = pytest.mark.skipif(not available(), reason="no fork on this platform")


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time [ns], CDR bytes) of every message, in file order (mcap library)."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data))
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def same(a: StepRecord, b: StepRecord) -> bool:
    """The same record, arrays included (bit for bit: the pickles are equal)."""
    return pickle.dumps(a) == pickle.dumps(b)


def test_read_aside_gives_the_inline_steps() -> None:
    reader = open_log(REF)
    inline = list(reader.iter_steps())
    aside = ReadAside(reader)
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


def _work(st: LoggedStep) -> object:
    """A work made in the child: the step's k and its frame's length, or a fault."""
    if st.k == 3:
        raise RuntimeError("a fault in the work")
    return (st.k, len(st.image_bytes or b""))


def test_read_aside_carries_what_its_work_made_of_each_step() -> None:
    reader = open_log(REF)
    want = [(st.k, len(st.image_bytes or b"")) for st in islice(reader.iter_steps(), 6)]
    aside = ReadAside(reader, work=_work)
    got = [st.ahead for st in islice(aside, 6)]
    aside.close()
    assert got == [None if k == 3 else (k, n) for k, n in want]  # a fault: nothing made
    assert all(st.ahead is None for st in islice(reader.iter_steps(), 3))  # inline: none


def test_a_frame_larger_than_a_slot_comes_through_the_pipe(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import replay.log.aside as aside_mod

    monkeypatch.setattr(aside_mod, "SLOT_BYTES", 1024)  # every frame of the log is larger
    reader = open_log(REF)
    inline = list(islice(reader.iter_steps(), 12))
    aside = ReadAside(reader)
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
        got.extend(st.k for st in ReadAside(reader))
    assert str(err.value) == str(inline.value)
    assert got == before  # every step read before the fault, then the fault


def test_close_stops_a_child_reading_ahead() -> None:
    aside = ReadAside(open_log(REF))
    assert [st.k for st in islice(aside, 3)] == [0, 1, 2]
    aside.close()
    assert not aside.running


def trace_writer(path: Path) -> LogWriter:
    return LogWriter(path, meta=dict(open_log(REF).meta), attachments={}, image_format="none")


def records(n: int) -> list[StepRecord]:
    return [st.record for st in islice(open_log(REF).iter_steps(), n)]


def test_write_aside_writes_what_the_writer_writes(tmp_path: Path) -> None:
    recs = records(STEPS)
    direct, aside = trace_writer(tmp_path / "direct.mcap"), WriteAside(
        trace_writer(tmp_path / "aside.mcap"))
    for rec in recs:
        direct.add_step(rec)
        aside.add_step(rec)
    assert direct.finish() == tmp_path / "direct.mcap"
    assert aside.finish() == tmp_path / "aside.mcap"
    assert messages(tmp_path / "aside.mcap") == messages(tmp_path / "direct.mcap")
    back = [st.record for st in open_log(tmp_path / "aside.mcap").iter_steps()]
    assert len(back) == len(recs) and all(map(same, back, recs))


def test_write_aside_raises_the_childs_fault_at_finish(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    aside = WriteAside(trace_writer(out))
    aside.add_step(records(1)[0])
    out.write_bytes(b"somebody else's file")  # the child's rename must not overwrite it
    with pytest.raises(LogError, match="exists, use --force"):
        aside.finish()
    assert out.read_bytes() == b"somebody else's file"
    assert (tmp_path / "out.mcap.partial").exists()


def test_write_aside_abort_leaves_the_partial_file(tmp_path: Path) -> None:
    direct, aside = trace_writer(tmp_path / "direct.mcap"), WriteAside(
        trace_writer(tmp_path / "aside.mcap"))
    for rec in records(5):
        direct.add_step(rec)
        aside.add_step(rec)
    direct.abort()
    aside.abort()
    assert not (tmp_path / "aside.mcap").exists()
    left = tmp_path / "aside.mcap.partial"
    assert left.read_bytes() == (tmp_path / "direct.mcap.partial").read_bytes()
    with pytest.raises(LogError, match="finish after finish/abort"):
        aside.finish()


def _available_in_a_daemon(q: object) -> None:
    q.put(available())  # type: ignore[attr-defined]


def test_a_daemonic_worker_reads_inline() -> None:
    """A multiprocessing (or Dask) worker may not fork: the log plant then reads inline."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    q = ctx.Queue()
    proc = ctx.Process(target=_available_in_a_daemon, args=(q,), daemon=True)
    proc.start()
    assert q.get(timeout=30) is False
    proc.join()


def test_abort_after_a_fault_of_the_child_does_not_raise(tmp_path: Path) -> None:
    """``abort`` follows another error (the one to see): a child that failed is quiet,
    while ``finish`` raises its fault."""
    import dataclasses

    import numpy as np

    from replay.log.aside import BATCH

    good = records(1)[0]
    bad = dataclasses.replace(good, command=np.zeros(5))  # a twist of 5 values
    for finish in (False, True):
        aside = WriteAside(trace_writer(tmp_path / f"out-{finish}.mcap"))
        for _ in range(BATCH):  # one full batch: the child writes it and fails
            aside.add_step(bad)
        if finish:
            with pytest.raises(LogError, match="a twist needs 6 values"):
                aside.finish()
        else:
            aside.abort()
            with pytest.raises(LogError, match="finish after finish/abort"):
                aside.finish()
