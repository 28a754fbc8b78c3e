"""Real robot bags: ROS 2 bag folders (sqlite3 or mcap storage), bare ros2 ``.mcap`` files
from other tools and ROS 1 ``.bag`` files, replayed through the same engine.

:class:`BagPlant` streams the mapped topics (see :mod:`replay.config.topicmap`) with rosbags'
``AnyReader``, one reader per topic, message by message: the bag is never loaded whole.
Step k is at ``t_k = t0 + k dt`` with ``t0`` the stamp of the first frame (header stamp,
else the bag timestamp); it sees the latest frame stamped at or before ``t_k`` if that
frame is at most ``dt/2`` old, else no image and a ``missing_frame`` event (the tracker
then reports a bad image: a tracker loss, never a crash). Frames are decoded only at
trigger instants, timed as ``decode_ms``.

The camera is the bag's (camera info beside the image topic or named, else the topic
map's intrinsics, else the scenario's) and the scenario is mapped to it
(:func:`replay.camera.for_camera`); the goal can come from a frame
(:mod:`replay.baggoal`). Frames are converted by the one conversion of
:mod:`replay.log.image`.

A bag holds no ground truth and the robot's motion is what was recorded, so a bag replay
is always a shadow (open-loop) replay: :func:`replay_bag` reports plant ``log``, recorded
policy ``unknown (real robot)`` and no reproduction verdict.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import struct
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from replay.config.camera import CameraModel, camera_model, pinhole
from replay.config.scenario import Scenario, load_scenario
from replay.config.topicmap import Marker, TopicMap, topic_map_from_args
from replay.engine.build import build_engine, build_tracker
from replay.engine.engine import Sink, WriterSink
from replay.engine.plant import Plant
from replay.engine.replay import ReplayRequest, ReplayResult, cannot_reproduce, trace_writer
from replay.engine.summary import RunResult
from replay.errors import ConfigError, LogError, short_list
from replay.log import ImageError, LogWriter, message_array
from replay.log.image import describe
from replay.log.reader import ROS1_MAGIC
from replay.stack.camera import for_camera
from replay.stack.scene import build_scene
from replay.types import F64, Applied, Event, EventKind, Observation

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
TEMPLATE = Path(__file__).parents[1] / "config" / "scenario_template.toml"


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
    if path.is_file() and path.suffix != ".bag" and _head(path).startswith(ROS1_MAGIC[:8]):
        raise LogError(f"{path}: a ROS 1 bag ({ROS1_MAGIC.decode().strip()}) named "
                       f"*{path.suffix}: rename it to *.bag")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # every rosbags fault is wrapped here
        if path.suffix == ".bag":
            raise LogError(ros1_fault(path, err)) from err
        raise LogError(f"{path}: not a readable ROS bag: {type(err).__name__}: {err}") from err
    try:
        _register_types(reader)
    except Exception as err:  # rosbags type system faults
        with contextlib.suppress(Exception):
            reader.close()
        raise LogError(f"{path}: cannot register the bag's message types: {err}") from err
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
        std = get_typestore(Stores.ROS2_HUMBLE)
        ts.register({k: v for k, v in std.fielddefs.items() if k not in ts.fielddefs})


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
    if _head(path).startswith(ROS1_MAGIC[:8]):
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


def _head(path: Path) -> bytes:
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
    raise ConfigError(f"{path}: {len(found)} image topics, pass --image-topic or --topic-map "
                      f"(the bag has: {_topic_list(reader)})")


def stamp_ns(msg: Any, bag_ns: int) -> int:
    """The header stamp of ``msg`` [ns], else (no header, zero stamp) the bag time [ns]."""
    header = getattr(msg, "header", None)
    if header is None:
        return bag_ns
    st = header.stamp
    t = int(st.sec) * 1_000_000_000 + int(st.nanosec)
    return t if t > 0 else bag_ns


class Stream:
    """One topic's messages in bag order as (stamp [ns], message), from its own reader."""

    def __init__(self, path: Path, role: str, topic: str) -> None:
        self.path, self.topic = path, topic
        self.reader = open_reader(path)
        self.conns = find_topic(self.reader, path, role, topic)
        self.count = sum(c.msgcount for c in self.conns)
        self._it = self._messages()

    def _messages(self) -> Iterator[tuple[int, Any]]:
        gen = self.reader.messages(connections=self.conns)
        while True:
            try:
                item = next(gen, None)
                if item is None:
                    return
                conn, bag_ns, raw = item
                msg = self.reader.deserialize(raw, normalise_type(conn.msgtype))
            except Exception as err:  # rosbags faults (corrupt chunk, bad CDR) end here
                raise LogError(f"{self.path}: cannot read topic {self.topic}: "
                               f"{type(err).__name__}: {err}") from err
            yield stamp_ns(msg, bag_ns), msg

    def next(self) -> tuple[int, Any] | None:
        """The next message, or None at the end of the topic."""
        return next(self._it, None)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.reader.close()


class _Latest:
    """The latest message of a stream stamped at or before a time, consumed in order.

    A message stamped at or before the latest one already seen is out of order: it is
    skipped, and :meth:`advance` returns a ``timestamp_order`` event for it.
    """

    def __init__(self, stream: Stream) -> None:
        self.stream = stream
        self.pending = stream.next()
        self.current: tuple[int, Any] | None = None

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


def _twist(msg: Any) -> F64:
    tw = msg.twist if hasattr(msg, "twist") else msg
    lin, ang = tw.linear, tw.angular
    return np.array([lin.x, lin.y, lin.z, ang.x, ang.y, ang.z], dtype=np.float64)


def decode_frame(msg: Any) -> tuple[NDArray[np.uint8] | None, str]:
    """An Image or CompressedImage message as a uint8 array (the one conversion,
    :func:`replay.log.message_array`), or None and why it does not decode."""
    try:
        return message_array(msg), ""
    except ImageError as err:
        return None, str(err)


def frame_text(msg: Any) -> str:
    """``sensor_msgs/msg/Image (bgr8 640x480)`` / ``... CompressedImage (jpeg)``."""
    if hasattr(msg, "encoding"):
        return f"{msg.__msgtype__} ({describe(str(msg.encoding), int(msg.width), int(msg.height))})"
    return f"{msg.__msgtype__} ({msg.format})"


def frame_size(msg: Any) -> tuple[int, int] | None:
    """(width, height) [px] of an Image (its fields) or a CompressedImage (decoded), None
    if unknown."""
    if msg.__msgtype__ != COMPRESSED:
        return int(msg.width), int(msg.height)
    img = decode_frame(msg)[0]
    return None if img is None else (int(img.shape[1]), int(img.shape[0]))


@dataclass(frozen=True)
class BagFacts:
    """What the plant found out about the bag (for notes and ``info``)."""

    image_topic: str
    frames: int  # messages on the image topic
    camera: CameraModel  # the frames' camera (the bag's, or the scenario's when it has none)


def info_topics(image: str) -> list[str]:
    """Where a camera info beside ``image`` would be: ``camera_info`` in each parent
    namespace, nearest first (``/cam/image/compressed`` -> ``/cam/image/camera_info``,
    ``/cam/camera_info``)."""
    parts = image.strip("/").split("/")
    return ["/" + "/".join([*parts[:n], "camera_info"]) for n in range(len(parts) - 1, -1, -1)]


def find_camera(reader: AnyReader, path: Path, tm: TopicMap, image: str) -> CameraModel | None:
    """The camera of the frames: the camera info of ``--camera-info-topic`` / the map, else
    one found beside the image topic, else the map's ``[intrinsics]``, else None."""
    topic = tm.camera_info_topic
    if not topic:
        have = {c.topic for c in reader.connections if c.msgtype == CAMERA_INFO}
        topic = next((t for t in info_topics(image) if t in have), "")
    if topic:
        return read_camera_info(path, topic)
    return tm.intrinsics


def read_camera_info(path: Path, topic: str) -> CameraModel:
    """The camera of the first ``CameraInfo`` message on ``topic`` (ROS 1 or ROS 2 fields)."""
    st = Stream(path, "camera_info_topic", topic)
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


def check_info_size(path: Path, image: str, camera: CameraModel) -> None:
    """A :class:`ConfigError` when the camera info's size [px] is not the first frame's."""
    st = Stream(path, "image_topic", image)
    try:
        first = st.next()
    finally:
        st.close()
    size = frame_size(first[1]) if first is not None else None
    if size is None or size == (camera.width, camera.height):
        return
    info = camera.source.removeprefix("camera info on ")
    raise ConfigError(f"{path}: camera info on {info} is {camera.width}x{camera.height} px but "
                      f"the frames on {image} are {size[0]}x{size[1]} px; pass "
                      f"--camera-info-topic with the camera info of {image}, or an "
                      "[intrinsics] table in --topic-map")


class BagPlant(Plant):
    """Plays a real robot's bag step by step (see the module docstring). ``camera``: the
    frames' camera; a frame of another size is one ``frame_size`` event per run (naming
    both sizes and the fix) and then a tracker loss on its step."""

    name = "bag"

    def __init__(self, path: str | Path, tm: TopicMap, dt: float, camera: CameraModel,
                 image_topic_name: str) -> None:
        self.path = bag_path(path)
        self.tm = tm
        self.dt_ns = round(dt * 1e9)
        self._streams: list[Stream] = []
        self.frames_decoded = 0
        self.decode_failures: Counter[str] = Counter()
        self._size_reported = False
        try:
            self._open(camera, image_topic_name)
        except BaseException:
            self.close()
            raise

    def _open(self, camera: CameraModel, topic: str) -> None:
        self._images = _Latest(self._stream("image_topic", topic))
        if self._images.pending is None:
            raise LogError(f"{self.path}: topic {topic} has no messages")
        self.t0 = self._images.pending[0]
        self.facts = BagFacts(topic, self._images.stream.count, camera)
        for role in ("twist_topic", "pose_topic"):
            if getattr(self.tm, role):
                with contextlib.closing(open_reader(self.path)) as probe:
                    find_topic(probe, self.path, role, getattr(self.tm, role))
        self._twists = self._latest("twist_topic")
        self._poses = self._latest("pose_topic")

    def _stream(self, role: str, topic: str) -> Stream:
        st = Stream(self.path, role, topic)
        self._streams.append(st)
        return st

    def _latest(self, role: str) -> _Latest | None:
        topic = getattr(self.tm, role)
        return _Latest(self._stream(role, topic)) if topic else None

    def t_of(self, k: int) -> int:
        """The bag time of step k [ns] (on the frames' clock)."""
        return self.t0 + k * self.dt_ns

    def observe(self, k: int, need_image: bool) -> Observation:
        t = self.t_of(k)
        events = self._images.advance(t, k)
        cur = self._images.current
        fresh = cur is not None and 2 * (t - cur[0]) <= self.dt_ns
        if not fresh and self._images.exhausted:
            return Observation(k=-1, t_ns=0)  # the bag has no more frames
        if not fresh:
            age = "none yet" if cur is None else f"latest {(t - cur[0]) / 1e6:.1f} ms old"
            events.append(Event(EventKind.MISSING_FRAME,
                                f"step {k}: no {self.facts.image_topic} frame within "
                                f"dt/2 before {t} ns ({age})"))
        image, decode_ms = None, 0.0
        if fresh and need_image and cur is not None:
            t_start = time.perf_counter()
            image, why = decode_frame(cur[1])
            decode_ms = (time.perf_counter() - t_start) * 1e3
            if image is None:
                self.decode_failures[why] += 1
                events.append(Event(EventKind.BAD_IMAGE,
                                    f"step {k}: the {frame_text(cur[1])} frame stamped "
                                    f"{cur[0]} ns does not decode: {why}"))
            else:
                self.frames_decoded += 1
                events += self._size_event(k, image)
        return Observation(k=k, t_ns=k * self.dt_ns, image=image, decode_ms=decode_ms,
                           events=tuple(events))

    def _size_event(self, k: int, image: NDArray[np.uint8]) -> list[Event]:
        """The ``frame_size`` event, the first time a frame's size is not the camera's."""
        cam = self.facts.camera
        h, w = image.shape[:2]
        if (w, h) == (cam.width, cam.height) or self._size_reported:
            return []
        self._size_reported = True
        return [Event(EventKind.FRAME_SIZE,
                      f"step {k}: {self.path}: the {self.facts.image_topic} frames are "
                      f"{w}x{h} px, the camera ({cam.source}) is {cam.width}x{cam.height} px; "
                      f"pass --camera-info-topic with this camera's info or an [intrinsics] "
                      f"table in --topic-map (reported once; every such frame is a tracker "
                      f"loss)")]

    def apply(self, k: int, v: F64) -> Applied:
        return Applied()  # a real bag has no ground truth; the robot moved as recorded

    def recorded_command(self, k: int) -> F64 | None:
        """The latest commanded twist stamped at or before step k [m/s, rad/s], if mapped."""
        if self._twists is None:
            return None
        self._twists.advance(self.t_of(k), k)
        cur = self._twists.current
        return None if cur is None else _twist(cur[1])

    def camera_pose(self, k: int) -> Any | None:
        """The latest ``PoseStamped`` camera pose stamped at or before step k, if mapped."""
        if self._poses is None:
            return None
        self._poses.advance(self.t_of(k), k)
        return None if self._poses.current is None else self._poses.current[1]

    def info(self) -> dict[str, Any]:
        return {"plant": self.name, "bag": str(self.path), "image_topic": self.facts.image_topic,
                "frames": self.facts.frames, "frames_decoded": self.frames_decoded,
                "decode_failures": sum(self.decode_failures.values()), "t0_ns": self.t0,
                "camera": self.facts.camera.describe()}

    def close(self) -> None:
        for st in self._streams:
            st.close()
        self._streams.clear()


def template_scenario() -> Scenario:
    """The scenario of a bag replayed without ``--scenario`` (the template file)."""
    return load_scenario(TEMPLATE)


def _scenario(args: argparse.Namespace, overrides: dict[str, dict[str, Any]],
              tm: TopicMap) -> tuple[Scenario, list[str]]:
    """The scenario for a bag: ``--scenario`` (else the template, when the goal comes from
    the bag), the overrides, and the map's ``dt`` [s]."""
    path = getattr(args, "scenario", None)
    if not path and not goal_requested(args):
        raise ConfigError("a real robot's bag needs --scenario, or --desired-from-frame / "
                          "--desired-from-time to take s* from the bag")
    sc = load_scenario(path) if path else template_scenario()
    notes = [] if path else [f"no --scenario: the controller of {TEMPLATE.name}"]
    sc = sc.replace(**overrides) if overrides else sc
    if tm.dt > 0 and tm.dt != sc.mpc.dt:
        notes.append(f"step length dt = {tm.dt:g} s from {tm.where} (the scenario has "
                     f"{sc.mpc.dt:g} s): the MPC predicts with the bag's dt")
        sc = sc.replace(mpc={"dt": tm.dt})
    return sc, notes


@dataclass(frozen=True)
class BagSetup:
    """Everything a bag replay is built from (also what ``stibvs-scenario from-bag`` writes)."""

    path: Path
    topic: str
    scenario: Scenario
    camera: CameraModel
    marker: Marker
    notes: list[str]
    reference: np.ndarray | None = None  # the orb tracker's reference image (goal frame)


def setup_bag(path: str | Path, args: argparse.Namespace,
              overrides: dict[str, dict[str, Any]]) -> BagSetup:
    """The image topic, the camera, the scenario mapped to it and the goal (see
    :mod:`replay.baggoal`) for a bag replay."""
    from replay.plants.baggoal import apply_goal

    p = bag_path(path)
    tm = topic_map_from_args(args)
    with contextlib.closing(open_reader(p)) as probe:
        topic = image_topic(probe, p, tm)
        find_topic(probe, p, "image_topic", topic)
        if tm.camera_info_topic:
            find_topic(probe, p, "camera_info_topic", tm.camera_info_topic)
        camera = find_camera(probe, p, tm, topic)
    if camera is not None and camera.source.startswith("camera info on "):
        check_info_size(p, topic, camera)
    sc, notes = _scenario(args, overrides, tm)
    if camera is None:
        camera = pinhole(sc.camera.width, sc.camera.height, sc.camera.focal_px,
                         f"scenario '{sc.name}'")
        notes.append(f"no camera info beside {topic} and no [intrinsics]: the scenario's "
                     f"camera {sc.camera.width}x{sc.camera.height} px, focal "
                     f"{sc.camera.focal_px:g} px is assumed")
    else:
        sc, rule = for_camera(sc, camera)
        notes.append(rule)
    marker = tm.marker.over(Marker.of(sc.marker))
    reference = None
    if goal_requested(args):
        goal = apply_goal(p, topic, sc, camera, marker, args)
        sc, marker, reference = goal.scenario, goal.marker, goal.reference
        notes += goal.notes
    elif sc.run.tracker == "orb":
        raise ConfigError(f"{p}: --tracker orb on a bag takes its reference image from the "
                          "goal frame: give --desired-from-frame K or --desired-from-time T")
    if marker != Marker.of(sc.marker):
        sc = sc.replace(marker=marker.to_dict())
    return BagSetup(p, topic, sc, camera, marker, notes, reference)


def goal_requested(args: argparse.Namespace) -> bool:
    """True when ``--desired-from-frame`` or ``--desired-from-time`` is given."""
    return getattr(args, "desired_from_frame", None) is not None or \
        getattr(args, "desired_from_time", None) is not None


def replay_bag(
    path: str | Path,
    args: argparse.Namespace,
    overrides: dict[str, dict[str, Any]],
    sinks: tuple[Sink, ...] = (),
) -> ReplayResult:
    """Shadow-replay a real robot's bag (see the module docstring)."""
    plant_flag = getattr(args, "plant", "auto") or "auto"
    if plant_flag not in ("auto", "log"):
        raise ConfigError(f"--plant {plant_flag} needs one of our logs; a real robot's bag "
                          "replays on its recorded frames (--plant log)")
    st = setup_bag(path, args, overrides)
    sc = st.scenario
    tm = topic_map_from_args(args)
    plant = BagPlant(st.path, tm, sc.mpc.dt, st.camera, st.topic)
    try:
        tracker = build_tracker(sc, st.reference, camera=st.camera)
        engine = build_engine(sc, build_scene(sc), tracker=tracker)
        steps = getattr(args, "steps", None) or sys.maxsize
        writer = _trace_writer(args, sc, plant)
        all_sinks = (*sinks, *([WriterSink(writer, frames=False)] if writer is not None else []))
        try:
            result = engine.run(plant, steps, sinks=all_sinks)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        output = str(writer.finish()) if writer is not None else None
    finally:
        plant.close()
    notes = st.notes + _notes(sc, plant, result)
    return ReplayResult(str(path), sc.trigger.policy, "unknown (real robot)", "log", result,
                        None, None, notes, output, decoded=plant.frames_decoded,
                        decode_failures=sum(plant.decode_failures.values()))


def _notes(sc: Scenario, plant: BagPlant, result: RunResult) -> list[str]:
    f = plant.facts
    failed = sum(plant.decode_failures.values())
    why = f", {failed} did not decode: {plant.decode_failures.most_common(1)[0][0]}" \
        if failed else ""
    return [
        f"shadow replay of a real robot's bag: the camera moved as recorded, so policy "
        f"{sc.trigger.policy}'s trigger counts, d and errors are what it computes on those "
        "frames, not what it would do in closed loop; no ground truth (errors are from the "
        "tracked features), no reproduction verdict",
        f"frames from {f.image_topic} ({f.frames} messages, {plant.frames_decoded} decoded"
        f"{why}), one step every {sc.mpc.dt:g} s from the first frame",
    ]


def _trace_writer(args: argparse.Namespace, sc: Scenario, plant: BagPlant) -> LogWriter | None:
    """The replay trace writer of ``-o/--output`` (a frameless stibvs log), or None."""
    output = getattr(args, "output", None)
    if not output:
        return None
    info = {k: str(v) for k, v in plant.info().items() if k != "plant"}
    return trace_writer(output, bool(getattr(args, "force", False)), sc, str(plant.path),
                        "log", info)


@dataclass(frozen=True)
class BagInput:
    """A ROS 1 or ROS 2 bag (opened by rosbags when it is replayed)."""

    path: Path

    @property
    def steps(self) -> int | None:
        return None

    def cannot_reproduce(self, request: ReplayRequest) -> str | None:
        return cannot_reproduce(None, request.overrides, request.plant)

    def replay(self, request: ReplayRequest, sinks: Sequence[Sink] = ()) -> ReplayResult:
        args = argparse.Namespace(**dataclasses.asdict(request))
        return replay_bag(self.path, args, request.overrides, tuple(sinks))


def open_ros2(path: Path) -> BagInput | None:
    """The ``ros2`` reader: a bag folder (``metadata.yaml``, ``*.db3`` or ``*.mcap``
    inside), a ``.db3`` or ``metadata.yaml``, or an MCAP file (the ``stibvs`` reader, first
    in the registry, has taken ours)."""
    if path.is_dir():
        inside = (path / "metadata.yaml").exists() or any(path.glob("*.db3")) or any(
            path.glob("*.mcap"))
        return BagInput(path) if inside else None
    if path.suffix == ".db3" or path.name == "metadata.yaml" or _head(path).startswith(
            b"\x89MCAP"):
        return BagInput(path)
    return None


def open_ros1(path: Path) -> BagInput | None:
    """The ``ros1`` reader: a ``.bag`` file or a file with the ``#ROSBAG`` magic."""
    if path.is_file() and (path.suffix == ".bag" or _head(path).startswith(b"#ROSBAG")):
        return BagInput(path)
    return None
