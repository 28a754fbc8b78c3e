"""The fast MCAP writer writes the bytes of ``mcap.writer.Writer``: for the same calls
(schemas and channels before and after messages, metadata and attachments between
chunks, chunks closed by a message and by a schema), and for whole logs written by
:class:`replay.log.LogWriter` with each writer behind it."""

from __future__ import annotations

import io
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

import replay.log.writer as log_writer
from replay.log.chunks import ChunkWriter


def _mcap_writer(stream: IO[bytes], chunk_size: int = 1 << 20) -> Writer:
    """``mcap``'s writer as :class:`replay.log.LogWriter` configured it before."""
    return Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD,
                  enable_crcs=True, enable_data_crcs=True)


def _calls(w: Any, rng: np.random.Generator) -> None:
    """A sequence of writer calls that exercises every record the writer makes."""
    w.start(profile="ros2", library="stibvs")
    w.add_metadata("stibvs", {"policy": "self", "k": "v" * 50})
    w.add_attachment(create_time=0, log_time=0, name="scenario.toml",
                     media_type="application/toml", data=b"format = 1\n")
    sa = w.register_schema("a/msg/A", "ros2msg", b"int64 k\n")
    ca = w.register_channel("/a", "cdr", sa)
    cb = w.register_channel("/b", "cdr", sa)
    for k in range(400):
        t = 1_000 * k + int(rng.integers(0, 3)) - 1  # times slightly out of order
        w.add_message(ca, log_time=t, data=rng.bytes(int(rng.integers(0, 300))),
                      publish_time=t)
        if k % 3 == 0:
            w.add_message(cb, log_time=t, data=rng.bytes(40), publish_time=t + 5)
        if k == 150:
            sb = w.register_schema("b/msg/B", "ros2msg", rng.bytes(5000))  # closes a chunk
            cc = w.register_channel("/c", "cdr", sb)
            w.add_metadata("second", {})
        if k > 150 and k % 7 == 0:
            w.add_message(cc, log_time=t, data=b"", publish_time=t, sequence=k)
    w.add_attachment(create_time=3, log_time=4, name="x.bin",
                     media_type="application/octet-stream", data=rng.bytes(1000))
    w.finish()


@pytest.mark.parametrize("chunk_size", [1 << 20, 4096, 100])
def test_the_same_bytes_as_mcap(chunk_size: int) -> None:
    ours, theirs = io.BytesIO(), io.BytesIO()
    _calls(ChunkWriter(ours, chunk_size=chunk_size), np.random.default_rng(3))
    _calls(_mcap_writer(theirs, chunk_size=chunk_size), np.random.default_rng(3))
    assert ours.getvalue() == theirs.getvalue()
    reader = make_reader(io.BytesIO(ours.getvalue()), validate_crcs=True)
    assert reader.get_summary() is not None
    assert sum(1 for _ in reader.iter_messages()) > 400


def test_a_log_is_the_same_file_as_with_mcaps_writer(
        tmp_path: Path, history: Any, write_fn: Callable[..., Path],
        monkeypatch: pytest.MonkeyPatch) -> None:
    # raw frames: a PNG log stores its (varying) encode times
    ours = write_fn(tmp_path / "ours.mcap", history, image_format="raw", chunk_size=64 * 1024)
    monkeypatch.setattr(log_writer, "ChunkWriter", _mcap_writer)
    theirs = write_fn(tmp_path / "theirs.mcap", history, image_format="raw",
                      chunk_size=64 * 1024)
    assert ours.read_bytes() == theirs.read_bytes()
