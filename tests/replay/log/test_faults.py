"""Refusals, cut-off and corrupt files: only LogError (or a clean, partial read) comes out;
the chunks of every MCAP compression are read."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from replay.cli.main import main as replay_main
from replay.errors import ForeignLogError, LogError
from replay.log import LogWriter, open_log
from replay.log.reader import LogReader

REPO = Path(__file__).resolve().parents[3]


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(start offset, end offset) of every chunk record [bytes]."""
    out = []
    with open(path, "rb") as f:
        start = f.tell()
        for rec in StreamReader(f, emit_chunks=True).records:
            end = f.tell()
            if isinstance(rec, Chunk):
                out.append((start, end))
            start = end
    return out


def _read_all(path: Path) -> tuple[LogReader, list[Any]]:
    log = open_log(path)
    return log, list(log.iter_steps())


def test_overwrite_refused_and_partial_renamed(tmp_path: Path, history: Any) -> None:
    path = tmp_path / "run.mcap"
    w = LogWriter(path, meta={"scenario_toml": "x = 1\n"})
    partial = Path(str(path) + ".partial")
    assert partial.exists() and not path.exists()
    for rec, img in history[:3]:
        w.add_step(rec, img)
    assert w.finish() == path
    assert path.exists() and not partial.exists()
    with pytest.raises(LogError, match=r"run\.mcap: exists, use --force"):
        LogWriter(path, meta={})
    with LogWriter(path, meta={}, force=True) as w2:
        w2.add_step(*history[0])
    assert open_log(path).steps == 1
    with pytest.raises(LogError, match="after finish"):
        w2.add_step(*history[1])


def test_abort_leaves_partial(tmp_path: Path, history: Any) -> None:
    path = tmp_path / "run.mcap"
    w = LogWriter(path, meta={}, chunk_size=32 * 1024)
    for rec, img in history:
        w.add_step(rec, img)
    w.abort()
    partial = Path(str(path) + ".partial")
    assert partial.exists() and not path.exists()
    log, steps = _read_all(partial)
    assert log.truncated_at is not None and 0 < len(steps) < len(history)
    assert log.last_step == steps[-1].k
    with pytest.raises(LogError, match="partial: exists"):
        LogWriter(path, meta={})


def test_exception_in_with_block_aborts(tmp_path: Path, history: Any) -> None:
    path = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError), LogWriter(path, meta={}) as w:
        w.add_step(*history[0])
        raise RuntimeError("boom")
    assert not path.exists() and Path(str(path) + ".partial").exists()


def test_cut_at_many_offsets(
    tmp_path: Path, png_log: Path, history: Any, same_fn: Callable[..., None]
) -> None:
    data = png_log.read_bytes()
    chunks = _chunks(png_log)
    assert len(chunks) >= 4
    ends = [e for _, e in chunks]
    cuts = sorted({5, 8, 20, 60, 200, 1000, *ends, *(e - 1 for e in ends), *(e + 7 for e in ends)})
    cuts += [len(data) // 3, len(data) // 2, len(data) - 1, len(data) - 8]
    for n in cuts:
        cut = tmp_path / f"cut{n}.mcap"
        cut.write_bytes(data[:n])
        try:
            log, steps = _read_all(cut)
        except LogError as err:
            assert str(cut) in str(err) and "\n" not in str(err)
            assert n < 100, f"cut at {n}: {err}"  # only a cut inside the header may raise
            continue
        assert log.truncated_at is not None and log.truncated_at <= n
        assert log.meta.get("policy") == "self" or n < 300
        for g, (rec, _) in zip(steps, history, strict=False):
            same_fn(rec, g.record, f"cut {n} step {rec.k}")
        assert log.steps == len(steps)
        if steps:
            assert log.last_step == steps[-1].k
        # every chunk that ends before the cut is read
        whole = sum(1 for e in ends if e <= n)
        if whole == len(ends):
            assert len(steps) == len(history)
        elif whole:
            assert len(steps) > 0


def test_sigkill_mid_run(tmp_path: Path) -> None:
    """A writer killed with SIGKILL leaves a .partial readable to its last complete chunk."""
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import sys, itertools, dataclasses
        sys.path[:0] = [{str(REPO)!r}, {str(Path(__file__).parent)!r}]
        from conftest import make_history
        from replay.log import LogWriter
        hist = make_history(30)
        w = LogWriter({str(path)!r}, meta={{"policy": "self"}}, chunk_size=64 * 1024)
        for i in itertools.count():
            rec, img = hist[i % 30]
            w.add_step(dataclasses.replace(rec, k=i, t_ns=i * 50_000_000), img)
            if i == 80:
                print("ready", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    partial = Path(str(path) + ".partial")
    assert not path.exists() and partial.exists()
    log, steps = _read_all(partial)
    assert log.truncated_at is not None
    assert len(steps) >= 50 and [g.k for g in steps] == list(range(len(steps)))
    assert log.meta["policy"] == "self"


def test_byte_flip_in_chunk_is_crc_error(tmp_path: Path, png_log: Path) -> None:
    data = bytearray(png_log.read_bytes())
    start, end = _chunks(png_log)[1]
    data[(start + end) // 2] ^= 0x01
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError) as info:
        open_log(bad)
    msg = str(info.value)
    assert msg == f"{bad}: CRC mismatch in chunk at offset {start}"


def test_byte_flip_after_open_is_the_chunks_crc_error(tmp_path: Path, png_log: Path) -> None:
    """A chunk that changes after the log was opened (its compressed bytes are checked
    against their CRC taken at the opening scan) fails where the chunk is read, with the
    message of a CRC mismatch found at opening; the steps before it are read."""
    bad = tmp_path / "flipped-later.mcap"
    bad.write_bytes(png_log.read_bytes())
    reader = open_log(bad)
    chunks = _chunks(bad)
    start, end = chunks[1]
    data = bytearray(bad.read_bytes())
    data[(start + end) // 2] ^= 0x01  # inside the compressed bytes
    bad.write_bytes(bytes(data))
    got: list[int] = []
    with pytest.raises(LogError) as info:
        got.extend(st.k for st in reader.iter_steps())
    assert str(info.value) == f"{bad}: CRC mismatch in chunk at offset {start}"
    assert len(got) >= 1  # the first chunk's steps


def test_byte_flip_in_truncated_file_is_crc_error(tmp_path: Path, png_log: Path) -> None:
    data = bytearray(png_log.read_bytes())
    chunks = _chunks(png_log)
    start, end = chunks[0]
    data[(start + end) // 2] ^= 0x40
    bad = tmp_path / "flipped-cut.mcap"
    bad.write_bytes(bytes(data[: chunks[2][1] + 3]))
    with pytest.raises(LogError, match=f"CRC mismatch in chunk at offset {start}$"):
        open_log(bad)


def test_missing_empty_random(tmp_path: Path) -> None:
    missing = tmp_path / "nope.mcap"
    with pytest.raises(LogError, match=f"{missing}: no such file"):
        open_log(missing)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match=f"{empty}: empty file"):
        open_log(empty)
    rnd = tmp_path / "random.mcap"
    rnd.write_bytes(os.urandom(4096))
    with pytest.raises(LogError, match=f"{rnd}: not an MCAP file"):
        open_log(rnd)
    d = tmp_path / "dir.mcap"
    d.mkdir()
    with pytest.raises(LogError, match=str(d)):
        open_log(d)


def test_magic_then_garbage(tmp_path: Path) -> None:
    p = tmp_path / "garbage.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + os.urandom(2000) + b"\x89MCAP0\r\n")
    with pytest.raises(LogError, match=str(p)):
        _read_all(p)


@pytest.mark.parametrize("profile", ["", "ros1", "x-custom"])
def test_other_profile_refused(tmp_path: Path, profile: str,
                               capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / f"prof-{profile or 'none'}.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/x", "json", sid)
        w.add_message(cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()  # type: ignore[no-untyped-call]
    with pytest.raises(ForeignLogError, match=f"{p}: profile is '{profile}', not 'ros2'"):
        open_log(p)
    # stibvs-replay then hands it to the bag reader, which refuses it in one line too
    assert replay_main([str(p), "--scenario", str(REPO / "datasets/scenarios/paper.toml")]) == 2
    assert "not a readable ROS bag" in capsys.readouterr().err


def test_foreign_type_on_our_topic(tmp_path: Path) -> None:
    p = tmp_path / "foreign.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        cid = w.register_channel("/stibvs/step", "cdr", sid)
        w.add_message(cid, log_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", publish_time=1)
        w.finish()  # type: ignore[no-untyped-call]
    with pytest.raises(LogError, match="/stibvs/step has type 'std_msgs/msg/String'"):
        open_log(p)


def test_bad_writer_arguments(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="image format 'jpeg'"):
        LogWriter(tmp_path / "a.mcap", meta={}, image_format="jpeg")
    with pytest.raises(LogError, match="must map a string"):
        LogWriter(tmp_path / "b.mcap", meta={"seed": 3})  # type: ignore[dict-item]


def _rewrite(src: Path, dst: Path, compression: CompressionType, data_crc: bool) -> None:
    """``src``'s records written again by ``mcap.writer.Writer``."""
    with open(src, "rb") as f, open(dst, "wb") as out:
        reader = make_reader(f)
        w = Writer(out, compression=compression, chunk_size=1 << 18,
                   enable_data_crcs=data_crc)
        w.start(profile=reader.get_header().profile, library="test")
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                assert schema is not None
                if schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                           schema.data)
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    channel.metadata)
            w.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time,
                          msg.sequence)
        w.finish()  # type: ignore[no-untyped-call]


def _steps(path: Path, thorough: bool = False) -> list[tuple[int, bytes, str]]:
    return [(st.k, bytes(st.image_bytes or b""), repr(st.record))
            for st in open_log(path, thorough=thorough).iter_steps()]


@pytest.mark.parametrize(("compression", "data_crc"), [
    (CompressionType.LZ4, True), (CompressionType.NONE, True), (CompressionType.ZSTD, False)])
def test_every_compression_reads_the_same_steps(tmp_path: Path, compression: CompressionType,
                                                data_crc: bool) -> None:
    want = _steps(REPO / "datasets" / "logs" / "paper-self-352.mcap")
    out = tmp_path / "rewritten.mcap"
    _rewrite(REPO / "datasets" / "logs" / "paper-self-352.mcap", out, compression, data_crc)
    assert len(want) == 170
    assert _steps(out) == want
    assert _steps(out, thorough=True) == want
    data = bytearray(out.read_bytes())
    start, end = _chunks(out)[1]
    data[(start + end) // 2] ^= 0x01
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogError, match=f"^{bad}: (CRC mismatch|corrupt chunk) "):
        _steps(bad)
