"""The project types' encoder against rosbags: random messages of every type (frame ids of
every length, arrays empty and not, so every alignment) encode to rosbags' bytes, and
the reference log's messages re-encode to themselves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from replay.log import flatcdr
from replay.log import schema as s

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"


def _fields(msgtype: str) -> tuple[flatcdr.Field, ...]:
    text = (s.MSG_DIR / f"{msgtype.rsplit('/', 1)[1]}.msg").read_text("utf-8")
    return flatcdr.fields_of(text)


def _value(f: flatcdr.Field, rng: np.random.Generator) -> Any:
    """A random value of field ``f``: arrays of 0 to 5 elements, strings of 0 to 6."""
    if f.array:
        n = int(rng.integers(0, 6))
        if f.kind == "bool":
            return rng.integers(0, 2, n).astype(bool)
        if f.kind == "int64":
            return rng.integers(-2**40, 2**40, n)
        return rng.standard_normal(n) * 10.0 ** rng.integers(-3, 4)
    if f.kind == "string":
        return "".join(rng.choice(list("abcé_ ")) for _ in range(int(rng.integers(0, 7))))
    if f.kind == "bool":
        return bool(rng.integers(0, 2))
    if f.kind == "uint32":
        return int(rng.integers(0, 2**32))
    if f.kind == "int64":
        return int(rng.integers(-2**62, 2**62))
    return float(rng.standard_normal() * 1e3)


@pytest.mark.parametrize("msgtype", s.PROJECT_TYPES)
def test_encode_matches_rosbags(msgtype: str) -> None:
    ts = s.typestore()
    rng = np.random.default_rng(len(msgtype))
    for i in range(60):
        frame = "camera_optical"[: i % 8]
        t_ns = int(rng.integers(0, 2**40))
        values = {f.name: _value(f, rng) for f in _fields(msgtype)}
        stamp = ts.types["builtin_interfaces/msg/Time"](t_ns // 10**9, t_ns % 10**9)
        msg = ts.types[msgtype](header=ts.types[s.HEADER](stamp, frame), **values)
        assert flatcdr.encode(msgtype, t_ns, frame, values) == bytes(
            ts.serialize_cdr(msg, msgtype)), (msgtype, i)


def test_the_reference_log_reencodes_to_itself() -> None:
    ts = s.typestore()
    seen = dict.fromkeys(s.PROJECT_TYPES, 0)
    with open(REF, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages():
            if schema is None or schema.name not in seen:
                continue
            msg = ts.deserialize_cdr(message.data, schema.name)
            values = {fl.name: getattr(msg, fl.name) for fl in _fields(schema.name)}
            t_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            assert flatcdr.encode(schema.name, t_ns, msg.header.frame_id, values) == bytes(
                message.data)
            seen[schema.name] += 1
    assert seen[s.STEP] > 100 and seen[s.PLAN] > 5 and seen[s.TRIGGER] > 5, seen


def test_a_type_that_is_not_flat_is_refused() -> None:
    with pytest.raises(flatcdr.FlatCdrError, match="not flat"):
        flatcdr.fields_of("std_msgs/Header header\ngeometry_msgs/Twist twist\n")
    with pytest.raises(flatcdr.FlatCdrError, match="starts with"):
        flatcdr.fields_of("int64 k\n")
    with pytest.raises(flatcdr.FlatCdrError, match="not a stibvs_msgs type"):
        flatcdr.plan_of(s.IMAGE)
