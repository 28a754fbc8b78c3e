"""Write-read round trip of a synthetic history, and decoding by independent readers."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from replay.log import decode_image, open_log
from replay.log import schema as s


def _expected_counts(history: Any, image_topic: str | None) -> dict[str, int]:
    n = len(history)
    trig = sum(1 for r, _ in history if r.triggered)
    frames = sum(1 for _, img in history if img is not None)
    c = {
        s.T_CAMERA_POSE: sum(1 for r, _ in history if r.truth is not None),
        s.T_TARGET_POSE: sum(1 for r, _ in history if r.truth is not None),
        s.T_JOINTS: sum(1 for r, _ in history if r.applied is not None),
        s.T_CMD: n,
        s.T_RECEIVED: sum(1 for r, _ in history if r.received is not None),
        s.T_ACHIEVED: sum(1 for r, _ in history if r.applied is not None),
        s.T_FEATURES: trig,
        s.T_PLAN: trig,
        s.T_TRIGGER: trig,
        s.T_COMPUTE: trig,
        s.T_EVENTS: sum(len(r.events) for r, _ in history),
        s.T_STEP: n,
    }
    if image_topic is not None:
        c[image_topic] = frames
        c[s.T_CAMERA_INFO] = frames
    return c


@pytest.mark.parametrize("fmt", ["png", "raw", "none"])
def test_round_trip(
    tmp_path: Path,
    history: Any,
    fmt: str,
    same_fn: Callable[..., None],
    write_fn: Callable[..., Path],
) -> None:
    path = write_fn(tmp_path / f"run-{fmt}.mcap", history, image_format=fmt)
    log = open_log(path)
    assert log.truncated_at is None
    assert log.steps == len(history) and log.last_step == history[-1][0].k
    assert log.meta["format_version"] == "1" and log.meta["policy"] == "self"
    assert log.scenario_text is not None and "synthetic" in log.scenario_text
    assert log.attachments["youbot.urdf"] == b"<robot name='youbot'/>"
    assert log.attachments["scenario.toml"].decode() == log.scenario_text
    topic = {"png": s.T_IMAGE_PNG, "raw": s.T_IMAGE_RAW, "none": None}[fmt]
    assert {t: c for t, (_, c) in log.topics.items()} == _expected_counts(history, topic)
    got = list(log.iter_steps())
    assert [g.k for g in got] == [r.k for r, _ in history]
    for g, (rec, img) in zip(got, history, strict=True):
        same_fn(rec, g.record, f"step {rec.k}")
        assert g.t_ns == rec.t_ns
        if fmt == "none" or img is None:
            assert g.image_bytes is None and decode_image(g) is None
            continue
        assert g.image_format == ("png" if fmt == "png" else "bgr8")
        assert (g.width, g.height) == (160, 120)
        out = decode_image(g)
        assert out is not None and out.dtype == np.uint8
        assert np.array_equal(out, img)  # PNG is lossless


def test_mono_raw_frame(tmp_path: Path, history: Any, write_fn: Callable[..., Path]) -> None:
    rec, img = history[0]
    assert img is not None
    mono = np.ascontiguousarray(img[:, :, 1])
    for fmt in ("png", "raw"):
        path = write_fn(tmp_path / f"mono-{fmt}.mcap", [(rec, mono)], image_format=fmt)
        (step,) = list(open_log(path).iter_steps())
        out = decode_image(step)
        assert out is not None and np.array_equal(out, mono)


def test_compute_and_encode_totals(tmp_path: Path, history: Any) -> None:
    from replay.log import LogWriter

    with LogWriter(tmp_path / "c.mcap", meta={}, focal_px=200.0) as w:
        for rec, img in history:
            w.add_step(rec, img)
    assert w.frames == sum(1 for _, i in history if i is not None)
    assert w.encode_ms_total > 0
    with open(tmp_path / "c.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        enc = [m.encode_ms for _, _, _, m in reader.iter_decoded_messages(topics=[s.T_COMPUTE])]
    trig_with_frame = [r for r, i in history if r.triggered and i is not None]
    assert len([e for e in enc if e > 0]) == len(trig_with_frame)
    assert sum(enc) <= w.encode_ms_total + 1e-9


def test_anyreader_fresh_decodes_everything(png_log: Path, history: Any) -> None:
    """A fresh AnyReader (standard store only) decodes every message from the schemas."""
    with AnyReader([png_log]) as r:
        assert r.typestore is not None
        counts: Counter[str] = Counter()
        steps = []
        for conn, _t, raw in r.messages():
            msg: Any = r.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.topic == s.T_STEP:
                steps.append(int(msg.k))
            if conn.topic == s.T_PLAN:
                assert len(msg.inputs) == 6 * 6 and len(msg.states) == 7 * 8
        types = {c.topic: c.msgtype for c in r.connections}
    assert dict(counts) == _expected_counts(history, s.T_IMAGE_PNG)
    assert steps == [rec.k for rec, _ in history]
    assert types[s.T_STEP] == s.STEP and types[s.T_IMAGE_PNG] == s.COMPRESSED_IMAGE


def test_mcap_ros2_decoder(png_log: Path, history: Any) -> None:
    with open(png_log, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        counts: Counter[str] = Counter()
        times: list[int] = []
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            assert message.log_time == message.publish_time
            if channel.topic == s.T_STEP:
                times.append(message.log_time)
                sec, ns = msg.header.stamp.sec, msg.header.stamp.nanosec
                assert sec * 10**9 + ns == message.log_time == msg.t_ns
            if channel.topic == s.T_CAMERA_INFO:
                assert list(msg.k) == [200.0, 0.0, 79.5, 0.0, 200.0, 59.5, 0.0, 0.0, 1.0]
        assert summary.statistics is not None
    assert dict(counts) == _expected_counts(history, s.T_IMAGE_PNG)
    assert times == [rec.t_ns for rec, _ in history]


def test_metadata_and_attachments_come_first(png_log: Path) -> None:
    from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata
    from mcap.stream_reader import StreamReader

    kinds = []
    with open(png_log, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            kinds.append(type(rec))
            if len(kinds) == 4:
                break
    assert kinds[0] is Header and kinds[1] is Metadata and kinds[2] is Attachment
    assert kinds[3] in (Attachment, Chunk, Channel, Message)
