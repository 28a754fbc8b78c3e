"""The write-behind thread writes exactly what the writer would, in order, and hands a
write error back to the caller (the partial file left as a killed writer leaves it)."""

from __future__ import annotations

from itertools import islice
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from replay.errors import LogError
from replay.log import LogWriter, decode_image, open_log
from replay.log import schema as s
from replay.log.provenance import logged_scenario
from replay.log.writer_thread import WriterThread

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"
STEPS = 40


def messages(path: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time [ns], CDR bytes) of every message, in file order (mcap library)."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data))
                for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def writer(path: Path) -> LogWriter:
    reader = open_log(REF)
    # raw frames, as given: no conversion, so the encode time (a logged field) is 0 in both
    return LogWriter(path, meta=dict(reader.meta), attachments=dict(reader.attachments),
                     image_format="raw", focal_px=logged_scenario(reader).camera.focal_px)


def test_same_messages_as_the_writer_itself(tmp_path: Path) -> None:
    steps = list(islice(open_log(REF).iter_steps(), STEPS))
    direct = writer(tmp_path / "direct.mcap")
    behind = WriterThread(writer(tmp_path / "behind.mcap"))
    for step in steps:
        image = decode_image(step)
        direct.add_step(step.record, image)
        behind.add_step(step.record, image)
    direct.finish()
    path = behind.finish()
    got, want = messages(path), messages(tmp_path / "direct.mcap")
    assert got == want and sum(1 for t, _, _ in got if t == s.T_STEP) == STEPS
    assert len(behind.write_ms) == STEPS


def test_a_write_error_reaches_the_caller(tmp_path: Path) -> None:
    steps = list(islice(open_log(REF).iter_steps(), 3))
    out = tmp_path / "bad.mcap"
    behind = WriterThread(writer(out), depth=2)
    behind.add_step(steps[0].record, decode_image(steps[0]))
    behind.add_step(steps[1].record, np.zeros((4, 4, 4), dtype=np.uint8))  # not HxW or HxWx3
    with pytest.raises(LogError, match="neither HxW nor HxWx3"):
        for step in steps[2:] * 50:  # never blocks on the stopped writer
            behind.add_step(step.record, decode_image(step))
        behind.finish()
    with pytest.raises(LogError, match="neither HxW nor HxWx3"):
        behind.finish()
    partial = Path(str(out) + s.PARTIAL_SUFFIX)
    assert not out.exists() and partial.exists()
    assert open_log(partial).steps <= 1
