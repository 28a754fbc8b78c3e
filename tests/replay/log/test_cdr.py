"""The hand-written CDR decoders against rosbags on every frame, camera info and twist of
the reference log, and on messages serialised here (frame ids of every length, so every
alignment after the header)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from replay.log import cdr
from replay.log import schema as s

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"


def _same(msgtype: str, data: bytes) -> int:
    """Decode with both; assert the fields a replay reads agree; 1."""
    ours = cdr.decode(msgtype, data)
    ref = s.typestore().deserialize_cdr(data, msgtype)
    assert ours is not None
    if isinstance(ours, cdr.RawFrame):
        assert (ours.height, ours.width, ours.encoding, ours.step, ours.is_bigendian) == (
            ref.height, ref.width, ref.encoding, ref.step, ref.is_bigendian)
        assert np.array_equal(ours.data, ref.data)
    elif isinstance(ours, cdr.ImageSize):
        assert (ours.height, ours.width) == (ref.height, ref.width)
    elif isinstance(ours, cdr.Joints):
        assert ours.name == tuple(ref.name)
        for a, b in ((ours.position, ref.position), (ours.velocity, ref.velocity),
                     (ours.effort, ref.effort)):
            assert np.array_equal(a, b)
    else:
        lin, ang = ref.twist.linear, ref.twist.angular
        assert ours.vector == (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z)
    return 1


def test_the_reference_log_decodes_the_same() -> None:
    counts = dict.fromkeys(cdr.DECODERS, 0)
    with open(REF, "rb") as f:
        for schema, _, message in make_reader(f).iter_messages():
            if schema is not None and schema.name in cdr.DECODERS:
                counts[schema.name] += _same(schema.name, message.data)
    assert all(n > 100 for n in counts.values()), counts


@pytest.mark.parametrize("frame_id", ["", "c", "ca", "cam", "camera", "camera_optical"])
def test_every_alignment_decodes_the_same(frame_id: str) -> None:
    ts = s.typestore()
    header = ts.types[s.HEADER](ts.types["builtin_interfaces/msg/Time"](3, 7), frame_id)
    vec = ts.types["geometry_msgs/msg/Vector3"]
    tw = ts.types[s.TWIST_STAMPED](header, ts.types["geometry_msgs/msg/Twist"](
        vec(0.1, -0.2, 0.3), vec(-1e-3, 2.5, np.pi)))
    img = ts.types[s.IMAGE](header, 3, 5, "mono8", 0, 5, np.arange(15, dtype=np.uint8))
    for msg, typ in ((tw, s.TWIST_STAMPED), (img, s.IMAGE)):
        _same(typ, bytes(ts.serialize_cdr(msg, typ)))


def test_other_encapsulations_are_left_to_rosbags() -> None:
    assert cdr.decode(s.IMAGE, b"\x00\x00\x00\x00" + bytes(40)) is None  # big endian
    assert cdr.decode(s.STEP, b"\x00\x01\x00\x00" + bytes(40)) is None  # not ours


def test_a_short_message_is_an_error() -> None:
    ts = s.typestore()
    header = ts.types[s.HEADER](ts.types["builtin_interfaces/msg/Time"](0, 0), "cam")
    img = ts.types[s.IMAGE](header, 4, 4, "mono8", 0, 4, np.arange(16, dtype=np.uint8))
    data = bytes(ts.serialize_cdr(img, s.IMAGE))
    with pytest.raises(cdr.CdrError, match="an image of 16 bytes runs past"):
        cdr.decode(s.IMAGE, data[:-3])


def test_the_typestore_has_humbles_definitions() -> None:
    """The log's typestore (standard types from ``msg/std/``) gives every topic's type the
    schema text a store built on rosbags' ROS 2 Humble store gives it (what the writer
    embeds, what readers decode with)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    humble = get_typestore(Stores.ROS2_HUMBLE)
    for name in s.PROJECT_TYPES:
        text = (s.MSG_DIR / f"{name.rsplit('/', 1)[1]}.msg").read_text(encoding="utf-8")
        humble.register(get_types_from_msg(text, name))
    for typ in sorted(set(s.TOPICS.values())):
        assert s.msgdef(typ) == humble.generate_msgdef(typ, ros_version=2)[0].encode(), typ


@pytest.mark.parametrize("frame_id", ["", "c", "world", "camera", "camera_optical"])
def test_the_encoders_write_what_rosbags_writes(frame_id: str) -> None:
    ts = s.typestore()
    t = ts.types
    t_ns = 12_345_678_901
    header = t[s.HEADER](t["builtin_interfaces/msg/Time"](12, 345_678_901), frame_id)
    vals = (0.1, -0.2, 0.3, -1e-3, 2.5, np.pi)
    vec = t["geometry_msgs/msg/Vector3"]
    tw = t[s.TWIST_STAMPED](header, t["geometry_msgs/msg/Twist"](vec(*vals[:3]), vec(*vals[3:])))
    assert cdr.twist_stamped(t_ns, frame_id, vals) == bytes(ts.serialize_cdr(tw, s.TWIST_STAMPED))
    pos, quat = (1.0, -2.0, 0.5), (0.0, 0.6, 0.0, 0.8)
    pose = t[s.POSE_STAMPED](header, t["geometry_msgs/msg/Pose"](
        t["geometry_msgs/msg/Point"](*pos), t["geometry_msgs/msg/Quaternion"](*quat)))
    assert cdr.pose_stamped(t_ns, frame_id, pos, quat) == bytes(
        ts.serialize_cdr(pose, s.POSE_STAMPED))


@pytest.mark.parametrize("frame_id", ["", "c", "base"])
@pytest.mark.parametrize("names", [(), ("a",), ("base_x", "base_y", "arm_joint_1"), ("ab", "c")])
@pytest.mark.parametrize("sizes", [(0, 0, 0), (1, 0, 0), (3, 3, 0), (2, 0, 1)])
def test_joint_state_encodes_and_decodes_like_rosbags(
        frame_id: str, names: tuple[str, ...], sizes: tuple[int, int, int]) -> None:
    ts = s.typestore()
    t = ts.types
    rng = np.random.default_rng(len(names) + sum(sizes))
    pos, vel, eff = (rng.standard_normal(n) for n in sizes)
    header = t[s.HEADER](t["builtin_interfaces/msg/Time"](12, 345_678_901), frame_id)
    msg = t[s.JOINT_STATE](header=header, name=list(names), position=pos, velocity=vel,
                           effort=eff)
    ref = bytes(ts.serialize_cdr(msg, s.JOINT_STATE))
    assert cdr.joint_state(12_345_678_901, frame_id, names, pos, vel, eff) == ref
    got = cdr.decode(s.JOINT_STATE, ref)
    assert isinstance(got, cdr.Joints) and got.name == names
    for a, b in ((got.position, pos), (got.velocity, vel), (got.effort, eff)):
        assert np.array_equal(a, b) and a.dtype == np.float64
