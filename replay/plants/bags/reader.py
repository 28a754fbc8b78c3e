"""Reading a real robot's bag: ROS 2 bag folders (sqlite3 or mcap storage), bare ros2
``.mcap`` files from other tools and ROS 1 ``.bag`` files, through rosbags' ``AnyReader``.

Each topic is read by its own reader, message by message (:class:`Stream`), so a bag is
never loaded whole; :class:`Latest` keeps the latest message at or before a time. Every
rosbags fault becomes a one-line :class:`LogError` naming the bag. Frames are converted by
the one conversion of :mod:`replay.log.image`; the camera comes from a camera info topic
(:func:`find_camera`).
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Generic, TypeGuard, TypeVar, cast

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, MessageDefinitionFormat, Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from replay.config.camera import CameraModel, camera_model
from replay.config.topicmap import TopicMap
from replay.errors import ConfigError, LogError, one_line, short_list
from replay.log import ImageError, message_array
from replay.log.image import describe, is_compressed, is_raw
from replay.log.reader import ROS1_MAGIC, SQLITE_MAGIC
from replay.log.rosmsg import CameraInfo, CameraInfo1, Frame, Image
from replay.types import Event, EventKind

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
ROLES: dict[str, tuple[str, ...]] = {  # topic map key -> accepted message types
    "image_topic": (IMAGE, COMPRESSED),
    "camera_info_topic": (CAMERA_INFO,),
    "twist_topic": (TWIST, TWIST_STAMPED),
    "pose_topic": (POSE_STAMPED,),
}


def bag_path(path: str | Path) -> Path:
    """The path rosbags opens: a ROS 2 bag's folder for its ``metadata.yaml`` or for a
    ``.db3`` beside one; a bare ``.db3`` (no ``metadata.yaml`` beside it) as it is."""
    p = Path(path)
    if p.is_file() and (p.name == "metadata.yaml" or
                        (p.suffix == ".db3" and (p.parent / "metadata.yaml").is_file())):
        return p.parent
    return p


def normalise_type(name: str) -> str:
    """A message type name with its ``msg`` part: ``sensor_msgs/Image`` (old ROS 2
    releases, ROS 1) becomes ``sensor_msgs/msg/Image``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 and all(parts) else name


def open_reader(path: Path) -> AnyReader:
    """An opened ``AnyReader`` over one bag; any fault is a :class:`LogError` naming it.

    Type names are normalised (:func:`normalise_type`) and every type the bag uses is
    registered: from the bag's own definitions (custom types too), else from the ROS 2
    Humble store."""
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        inside = sorted(x.name for x in path.iterdir() if x.suffix in (".db3", ".mcap"))
        hint = f": pass the storage file ({short_list(inside)})" if inside else ""
        raise LogError(f"{path}: a folder, but not a ROS 2 bag (no metadata.yaml){hint}")
    if path.is_file() and path.suffix != ".db3" and file_head(path).startswith(SQLITE_MAGIC):
        raise LogError(f"{path}: an SQLite file (a ROS 2 bag's storage) named "
                       f"*{path.suffix}: rename it to *.db3")
    if path.is_file() and path.suffix != ".bag" and file_head(path).startswith(ROS1_MAGIC[:8]):
        raise LogError(f"{path}: a ROS 1 bag ({ROS1_MAGIC.decode().strip()}) named "
                       f"*{path.suffix}: rename it to *.bag")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # every rosbags fault is wrapped here
        if path.suffix == ".bag":
            raise LogError(ros1_fault(path, err)) from err
        raise LogError(f"{path}: not a readable ROS bag: {one_line(err)}") from err
    try:
        _register_types(reader)
    except Exception as err:  # rosbags type system faults
        with contextlib.suppress(Exception):
            reader.close()
        raise LogError(f"{path}: cannot register the bag's message types: "
                       f"{one_line(err)}") from err
    return reader


def _register_types(reader: AnyReader) -> None:
    """Register the normalised name of every type the bag uses, from its definition in the
    bag, else from the ROS 2 Humble store (with the types that one needs)."""
    ts = reader.typestore
    for c in reader.connections:
        name = normalise_type(c.msgtype)
        if name not in ts.fielddefs and c.msgdef.format == MessageDefinitionFormat.MSG:
            ts.register(get_types_from_msg(c.msgdef.data, name))
    if reader.is2:
        std = get_typestore(Stores.ROS2_HUMBLE).fielddefs
        need = [normalise_type(c.msgtype) for c in reader.connections]
        seen: set[str] = set()
        add: dict[str, Any] = {}
        while need:  # the used types and what they contain, not the whole store (0.35 s)
            name = need.pop()
            if name in seen:
                continue
            seen.add(name)
            if name not in ts.fielddefs and name in std:
                add[name] = std[name]
            fields = (ts.fielddefs.get(name) or std.get(name) or ((), ()))[1]
            need += [t for _, node in fields for t in _named(node)]
        ts.register(add)


def _named(node: Any) -> list[str]:
    """The message types a field of rosbags' parse refers to: ``(NAME, type)``, or an
    array or sequence ``(kind, (element, count))`` of one."""
    kind, payload = node
    if kind == Nodetype.NAME:
        return [normalise_type(payload)]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _named(payload[0])
    return []


def ros1_fault(path: Path, err: Exception) -> str:
    """One sentence for a ROS 1 bag rosbags cannot open: a cut-off or unindexed bag gets
    the ``rosbag reindex`` hint."""
    size = path.stat().st_size
    index = _ros1_index_pos(path)
    hint = f"run `rosbag reindex {path.name}` and replay the reindexed bag"
    if index == 0:
        return f"{path}: a ROS 1 bag without an index (a recording never closed); {hint}"
    if index is not None and index >= size:
        return (f"{path}: a truncated ROS 1 bag (its index at byte {index} is past the end, "
                f"{size} bytes); {hint}")
    if index is not None:
        return f"{path}: a ROS 1 bag whose index at byte {index} is cut off or damaged; {hint}"
    if file_head(path).startswith(ROS1_MAGIC[:8]):
        return f"{path}: a truncated ROS 1 bag ({size} bytes): its header record is incomplete"
    why = " ".join(str(a) for a in err.args if isinstance(a, str)) or type(err).__name__
    return f"{path}: not a readable ROS 1 bag: {why}"


def _ros1_index_pos(path: Path) -> int | None:
    """``index_pos`` [byte offset] of a ROS 1 bag's header record, None if unreadable
    (format 2.0: magic, then a record of a length-prefixed ``name=value`` header)."""
    with contextlib.suppress(OSError, struct.error, ValueError):
        with open(path, "rb") as f:
            if f.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
                return None
            (hlen,) = struct.unpack("<I", f.read(4))
            head = f.read(min(hlen, 4096))
        i = 0
        while i + 4 <= len(head):
            (n,) = struct.unpack_from("<I", head, i)
            name, _, value = head[i + 4 : i + 4 + n].partition(b"=")
            if name == b"index_pos" and len(value) == 8:
                return int(struct.unpack("<Q", value)[0])
            i += 4 + n
    return None


def file_head(path: Path) -> bytes:
    """The first 16 bytes of a file (its magic); a :class:`LogError` when it does not read."""
    try:
        with open(path, "rb") as f:
            return f.read(16)
    except OSError as err:
        raise LogError(f"{path}: cannot read: {err.strerror}") from err


def _topic_list(reader: AnyReader) -> str:
    items = sorted((c.topic, normalise_type(c.msgtype)) for c in reader.connections)
    return short_list([f"{t} ({typ})" for t, typ in dict(items).items()]) or "no topics"


def find_topic(reader: AnyReader, path: Path, role: str, topic: str) -> list[Connection]:
    """The connections of ``topic``, checked against the types ``role`` accepts."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        raise LogError(f"{path}: no topic {topic} ({role}); the bag has: {_topic_list(reader)}")
    bad = sorted({normalise_type(c.msgtype) for c in conns} - set(ROLES[role]))
    if bad:
        raise LogError(f"{path}: topic {topic} ({role}) has type {bad[0]}, expected "
                       f"{' or '.join(ROLES[role])}")
    return conns


def image_topic(reader: AnyReader, path: Path, tm: TopicMap) -> str:
    """The mapped image topic, or the bag's only image topic when none is mapped."""
    if tm.image_topic:
        return tm.image_topic
    found = sorted({c.topic for c in reader.connections
                    if normalise_type(c.msgtype) in ROLES["image_topic"]})
    if len(found) == 1:
        return found[0]
    if not found:
        raise LogError(f"{path}: the bag has no image topics ({' or '.join(ROLES['image_topic'])}"
                       f"); its topics: {_topic_list(reader)}")
    raise ConfigError(f"{path}: {len(found)} image topics, pass --image-topic or --topic-map "
                      f"(the bag has: {_topic_list(reader)})")


#: a message of one topic (the type its role accepts, checked by :func:`find_topic`)
M = TypeVar("M", covariant=True)
T = TypeVar("T")


def stamp_ns(msg: object, bag_ns: int) -> int:
    """The header stamp of ``msg`` [ns], else (no header, zero stamp) the bag time [ns]."""
    header = getattr(msg, "header", None)
    if header is None:
        return bag_ns
    st = header.stamp
    t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return t if t > 0 else bag_ns


class Stream(Generic[M]):
    """One topic's messages in bag order as (stamp [ns], message), from its own reader;
    ``M`` is the message type of the topic's role (``Stream[Frame](path, "image_topic",
    topic)``)."""

    def __init__(self, path: Path, role: str, topic: str) -> None:
        self.path, self.topic = path, topic
        self.reader = open_reader(path)
        self.conns = find_topic(self.reader, path, role, topic)
        self.count = sum(c.msgcount for c in self.conns)
        self._it = self._messages()

    def _messages(self) -> Iterator[tuple[int, M]]:
        gen = self.reader.messages(connections=self.conns)
        while True:
            try:
                item = next(gen, None)
                if item is None:
                    return
                conn, bag_ns, raw = item
                # rosbags types a message as object: its type is the role's (find_topic)
                msg = cast(M, self.reader.deserialize(raw, normalise_type(conn.msgtype)))
            except Exception as err:  # rosbags faults (corrupt chunk, bad CDR) end here
                raise LogError(f"{self.path}: cannot read topic {self.topic}: "
                               f"{one_line(err)}") from err
            yield stamp_ns(msg, bag_ns), msg

    def next(self) -> tuple[int, M] | None:
        """The next message, or None at the end of the topic."""
        return next(self._it, None)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.reader.close()


class Latest(Generic[T]):
    """The latest message of a stream stamped at or before a time, consumed in order.

    A message stamped at or before the latest one already seen is out of order: it is
    skipped, and :meth:`advance` returns a ``timestamp_order`` event for it.
    """

    def __init__(self, stream: Stream[T]) -> None:
        self.stream = stream
        self.pending = stream.next()
        self.current: tuple[int, T] | None = None

    def advance(self, t_ns: int, k: int) -> list[Event]:
        """Consume every message stamped at or before ``t_ns`` [ns]; events of step k."""
        events: list[Event] = []
        while self.pending is not None and self.pending[0] <= t_ns:
            stamp = self.pending[0]
            if self.current is not None and stamp <= self.current[0]:
                events.append(Event(EventKind.TIMESTAMP_ORDER,
                                    f"step {k}: a {self.stream.topic} message stamped "
                                    f"{stamp} ns, not after {self.current[0]} ns"))
            else:
                self.current = self.pending
            self.pending = self.stream.next()
        return events

    @property
    def exhausted(self) -> bool:
        return self.pending is None


def decode_frame(msg: Frame) -> tuple[NDArray[np.uint8] | None, str]:
    """An Image or CompressedImage message as a uint8 array (the one conversion,
    :func:`replay.log.message_array`), or None and why it does not decode."""
    try:
        return message_array(msg), ""
    except ImageError as err:
        return None, str(err)


def frame_text(msg: Frame) -> str:
    """``sensor_msgs/msg/Image (bgr8 640x480)`` / ``... CompressedImage (jpeg)``."""
    if is_raw(msg):
        return f"{msg.__msgtype__} ({describe(str(msg.encoding), int(msg.width), int(msg.height))})"
    if is_compressed(msg):
        return f"{msg.__msgtype__} ({msg.format})"
    return msg.__msgtype__  # neither field: not a frame


def _not_compressed(msg: Frame) -> TypeGuard[Image]:
    return msg.__msgtype__ != COMPRESSED


def frame_size(msg: Frame) -> tuple[int, int] | None:
    """(width, height) [px] of an Image (its fields) or a CompressedImage (decoded), None
    if unknown."""
    if _not_compressed(msg):
        return int(msg.width), int(msg.height)
    img = decode_frame(msg)[0]
    return None if img is None else (int(img.shape[1]), int(img.shape[0]))


def info_topics(image: str) -> list[str]:
    """Where a camera info beside ``image`` would be: ``camera_info`` in each parent
    namespace, nearest first (``/cam/image/compressed`` -> ``/cam/image/camera_info``,
    ``/cam/camera_info``)."""
    parts = image.strip("/").split("/")
    return ["/" + "/".join([*parts[:n], "camera_info"]) for n in range(len(parts) - 1, -1, -1)]


def find_camera(reader: AnyReader, path: Path, tm: TopicMap, image: str) -> CameraModel | None:
    """The camera of the frames: the camera info of ``--camera-info-topic`` / the map, else
    one found beside the image topic (not with ``--camera-info-topic ''``), else the map's
    ``[intrinsics]``, else None."""
    if tm.no_camera_info:
        return tm.intrinsics
    topic = tm.camera_info_topic
    if not topic:
        have = {c.topic for c in reader.connections if c.msgtype == CAMERA_INFO}
        topic = next((t for t in info_topics(image) if t in have), "")
    if topic:
        return read_camera_info(path, topic)
    return tm.intrinsics


def read_camera_info(path: Path, topic: str) -> CameraModel:
    """The camera of the first ``CameraInfo`` message on ``topic`` (ROS 1 or ROS 2 fields)."""
    st = Stream[CameraInfo | CameraInfo1](path, "camera_info_topic", topic)
    try:
        first = st.next()
    finally:
        st.close()
    if first is None:
        raise LogError(f"{path}: topic {topic} (camera_info_topic) has no messages")
    m = first[1]
    k = m.k if hasattr(m, "k") else m.K
    d = m.d if hasattr(m, "d") else m.D
    return camera_model(int(m.width), int(m.height), [float(x) for x in k],
                        str(m.distortion_model), [float(x) for x in d],
                        f"camera info on {topic}")


def first_frame_size(path: Path, image: str) -> tuple[int, int] | None:
    """(width, height) [px] of the first frame on ``image``, None if unknown."""
    st = Stream[Frame](path, "image_topic", image)
    try:
        first = st.next()
    finally:
        st.close()
    return frame_size(first[1]) if first is not None else None


def check_scenario_size(path: Path, image: str, width: int, height: int, why: str) -> None:
    """A :class:`ConfigError` when the frames are not the scenario's camera's size [px]
    (the camera used when the bag gives none; ``why`` says why it gives none)."""
    size = first_frame_size(path, image)
    if size is None or size == (width, height):
        return
    raise ConfigError(f"{path}: {why}, and the frames on {image} are {size[0]}x{size[1]} px "
                      f"while the scenario's camera is {width}x{height} px; pass "
                      "--camera-info-topic with the camera info of these frames, an "
                      "[intrinsics] table in --topic-map, or a --scenario for this camera")


def check_info_size(path: Path, image: str, camera: CameraModel) -> None:
    """A :class:`ConfigError` when the camera info's size [px] is not the first frame's."""
    size = first_frame_size(path, image)
    if size is None or size == (camera.width, camera.height):
        return
    info = camera.source.removeprefix("camera info on ")
    raise ConfigError(f"{path}: camera info on {info} is {camera.width}x{camera.height} px but "
                      f"the frames on {image} are {size[0]}x{size[1]} px; pass "
                      f"--camera-info-topic with the camera info of {image}, or an "
                      "[intrinsics] table in --topic-map")
