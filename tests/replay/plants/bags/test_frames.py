"""Broken frames in a bag: corrupt JPEG frames in the middle are decode failures (counted,
an event each, a note, never tracked, the decoder's message not printed); frames of an
unsupported format are named as such."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.engine.engine import HistorySink
from replay.errors import NothingTracked
from replay.plants.bags import BagOptions, GoalOptions
from replay.plants.bags.export import open_writer
from replay.plants.bags.synth import write_bag
from replay.runs.bag import replay_bag
from replay.types import EventKind

WARNING = "jpeg frame: the decoder warns: Corrupt JPEG data: premature end of data segment"


def test_corrupt_frames_in_the_middle_are_not_tracked(
        tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "c.bag", "ros1", "pinhole", frames=10, corrupt=(4, 5))
    h = HistorySink()
    capfd.readouterr()
    res = replay_bag(bag, BagOptions(goal=GoalOptions(frame=-1)), {"run": {"tracker": "aruco"}},
                     sinks=(h,))
    out, err = capfd.readouterr()
    assert "Corrupt JPEG" not in out + err
    assert (res.decoded, res.decode_failures) == (8, 2)
    assert res.result.tracked_steps == 8
    for r in h.records:
        bad = [e for e in r.events if e.kind is EventKind.BAD_IMAGE]
        assert bool(bad) == (r.k in (4, 5))
        if bad:
            assert WARNING in bad[0].detail
            assert r.track is None or r.track.status == "bad_image"
        else:
            assert r.track is not None and r.track.ok
    assert any(f"10 messages, 8 decoded, 2 did not decode: {WARNING}" in n for n in res.notes)


def test_unsupported_format_is_named(tmp_path: Path) -> None:
    bag = tmp_path / "q.bag"
    w, msgs = open_writer(bag, "ros1")
    try:
        conn = w.add_connection("/cam/image/compressed", "sensor_msgs/msg/CompressedImage",
                                typestore=msgs.ts)
        for i in range(3):
            t = 1_000_000_000 + i * 100_000_000
            w.write(conn, t, msgs.serialize(msgs.compressed(b"qoif\x00\x00\x01\x00", "qoi", t)))
    finally:
        w.close()
    with pytest.raises(NothingTracked) as err:
        replay_bag(bag, BagOptions(goal=GoalOptions(frame=-1)), {"run": {"tracker": "aruco"}})
    assert "does not decode: qoi is not a supported CompressedImage format; supported: " \
        "jpeg, png" in str(err.value)
