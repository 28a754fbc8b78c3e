"""Real robot bags: ROS 2 bag folders (sqlite3 or mcap storage), bare ros2 ``.mcap`` files
from other tools and ROS 1 ``.bag`` files, replayed through the same engine.

:class:`BagPlant` streams the mapped topics (see :mod:`replay.config.topicmap`) with rosbags'
``AnyReader``, one reader per topic, message by message: the bag is never loaded whole.
Step k is at ``t_k = t0 + k dt`` with ``t0`` the stamp of the first frame (header stamp,
else the bag timestamp); it sees the latest frame stamped at or before ``t_k`` if that
frame is at most ``dt/2`` old, else no image and a ``missing_frame`` event (the tracker
then reports a bad image: a tracker loss, never a crash). Frames are decoded only at
trigger instants, timed as ``decode_ms``.

A bag holds no ground truth and the robot's motion is what was recorded, so a bag replay
is always a shadow (open-loop) replay: :func:`replay_bag` reports plant ``log``, recorded
policy ``unknown (real robot)`` and no reproduction verdict.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore

from replay.config.scenario import Scenario, load_scenario
from replay.config.topicmap import TopicMap, topic_map_from_args
from replay.engine.build import build_engine
from replay.engine.engine import Sink, WriterSink
from replay.engine.plant import Plant
from replay.engine.replay import ReplayResult, trace_writer
from replay.engine.summary import RunResult
from replay.errors import ConfigError, LogError
from replay.log import LogWriter
from replay.stack.scene import build_scene
from replay.types import F64, Applied, Observation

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
#: raw encoding -> (channels, numpy dtype, conversion to BGR/mono or None)
_ENCODINGS: dict[str, tuple[int, str, int | None]] = {
    "bgr8": (3, "u1", None), "8UC3": (3, "u1", None), "rgb8": (3, "u1", cv2.COLOR_RGB2BGR),
    "mono8": (1, "u1", None), "8UC1": (1, "u1", None), "bgra8": (4, "u1", cv2.COLOR_BGRA2BGR),
    "rgba8": (4, "u1", cv2.COLOR_RGBA2BGR), "mono16": (1, "u2", None), "16UC1": (1, "u2", None),
}
_FOCAL_TOL_PX = 1.0


def bag_path(path: str | Path) -> Path:
    """The path rosbags opens: a ROS 2 bag's folder for its ``.db3``/``metadata.yaml``."""
    p = Path(path)
    if p.is_file() and (p.suffix == ".db3" or p.name == "metadata.yaml"):
        return p.parent
    return p


def open_reader(path: Path) -> AnyReader:
    """An opened ``AnyReader`` over one bag; any fault is a :class:`LogError` naming it."""
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    if path.is_file() and path.suffix != ".bag" and _head(path).startswith(b"#ROSBAG"):
        raise LogError(f"{path}: a ROS 1 bag, but not named *.bag (rename it)")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as err:  # every rosbags fault is wrapped here
        raise LogError(f"{path}: not a readable ROS bag: {type(err).__name__}: {err}") from err
    return reader


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(16)
    except OSError as err:
        raise LogError(f"{path}: cannot read: {err.strerror}") from err


def _topic_list(reader: AnyReader) -> str:
    items = sorted((c.topic, c.msgtype) for c in reader.connections)
    return ", ".join(f"{t} ({typ})" for t, typ in dict(items).items()) or "no topics"


def find_topic(reader: AnyReader, path: Path, role: str, topic: str) -> list[Connection]:
    """The connections of ``topic``, checked against the types ``role`` accepts."""
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        raise LogError(f"{path}: no topic {topic} ({role}); the bag has: {_topic_list(reader)}")
    bad = sorted({c.msgtype for c in conns} - set(ROLES[role]))
    if bad:
        raise LogError(f"{path}: topic {topic} ({role}) has type {bad[0]}, expected "
                       f"{' or '.join(ROLES[role])}")
    return conns


def image_topic(reader: AnyReader, path: Path, tm: TopicMap) -> str:
    """The mapped image topic, or the bag's only image topic when none is mapped."""
    if tm.image_topic:
        return tm.image_topic
    found = sorted({c.topic for c in reader.connections if c.msgtype in ROLES["image_topic"]})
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


class _Stream:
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
                msg = self.reader.deserialize(raw, conn.msgtype)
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

    def __init__(self, stream: _Stream) -> None:
        self.stream = stream
        self.pending = stream.next()
        self.current: tuple[int, Any] | None = None

    def advance(self, t_ns: int, k: int) -> list[str]:
        """Consume every message stamped at or before ``t_ns`` [ns]; events of step k."""
        events: list[str] = []
        while self.pending is not None and self.pending[0] <= t_ns:
            stamp = self.pending[0]
            if self.current is not None and stamp <= self.current[0]:
                events.append(f"timestamp_order: step {k}: a {self.stream.topic} message "
                              f"stamped {stamp} ns, not after {self.current[0]} ns")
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


def _raw_image(msg: Any) -> NDArray[np.uint8] | None:
    """A ``sensor_msgs/msg/Image`` as BGR or mono uint8 (mono16 keeps its high byte)."""
    enc = _ENCODINGS.get(str(msg.encoding))
    if enc is None:
        return None
    ch, kind, conv = enc
    w, h, step = int(msg.width), int(msg.height), int(msg.step)
    dt = np.dtype(kind).newbyteorder(">" if msg.is_bigendian else "<")
    row = w * ch * dt.itemsize
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if w <= 0 or h <= 0 or step < row or data.size < step * (h - 1) + row:
        return None
    rows = np.lib.stride_tricks.as_strided(data, (h, row), (step, 1))
    px: NDArray[Any] = np.ascontiguousarray(rows).view(dt)
    if dt.itemsize == 2:
        px = np.right_shift(px.astype(np.uint16), 8)
    a: NDArray[Any] = px.astype(np.uint8).reshape((h, w) if ch == 1 else (h, w, ch))
    if conv is not None:
        a = np.asarray(cv2.cvtColor(a, conv))
    return np.ascontiguousarray(a, dtype=np.uint8)


def _compressed_image(msg: Any) -> NDArray[np.uint8] | None:
    """A ``sensor_msgs/msg/CompressedImage`` (PNG, JPEG, ...) as BGR or mono uint8."""
    buf = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    dec = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if dec is None:
        return None
    out: NDArray[Any] = np.asarray(dec)
    if out.dtype == np.uint16:
        out = np.right_shift(out, 8).astype(np.uint8)
    if out.dtype != np.uint8:
        return None
    if out.ndim == 3 and out.shape[2] == 4:
        out = np.asarray(cv2.cvtColor(out, cv2.COLOR_BGRA2BGR))
    return np.ascontiguousarray(out, dtype=np.uint8)


def decode_frame(msg: Any) -> NDArray[np.uint8] | None:
    """An Image or CompressedImage message as a uint8 array, None if it does not decode."""
    try:
        if msg.__msgtype__ == COMPRESSED:
            return _compressed_image(msg)
        return _raw_image(msg)
    except (cv2.error, ValueError, TypeError, AttributeError):
        return None


@dataclass(frozen=True)
class BagFacts:
    """What the plant found out about the bag (for notes and ``info``)."""

    image_topic: str
    frames: int  # messages on the image topic
    camera_check: str  # how the intrinsics were checked


class BagPlant(Plant):
    """Plays a real robot's bag step by step (see the module docstring)."""

    name = "bag"

    def __init__(self, path: str | Path, sc: Scenario, tm: TopicMap, dt: float) -> None:
        self.path = bag_path(path)
        self.sc, self.tm = sc, tm
        self.dt_ns = round(dt * 1e9)
        self._streams: list[_Stream] = []
        try:
            self._open()
        except BaseException:
            self.close()
            raise
        self.frames_decoded = 0

    def _open(self) -> None:
        probe = open_reader(self.path)
        try:
            topic = image_topic(probe, self.path, self.tm)
            for role in ("camera_info_topic", "twist_topic", "pose_topic"):
                if getattr(self.tm, role):
                    find_topic(probe, self.path, role, getattr(self.tm, role))
        finally:
            with contextlib.suppress(Exception):
                probe.close()
        self._images = _Latest(self._stream("image_topic", topic))
        if self._images.pending is None:
            raise LogError(f"{self.path}: topic {topic} has no messages")
        self.t0 = self._images.pending[0]
        check = self._check_camera()
        self.facts = BagFacts(topic, self._images.stream.count, check)
        self._twists = self._latest("twist_topic")
        self._poses = self._latest("pose_topic")

    def _stream(self, role: str, topic: str) -> _Stream:
        st = _Stream(self.path, role, topic)
        self._streams.append(st)
        return st

    def _latest(self, role: str) -> _Latest | None:
        topic = getattr(self.tm, role)
        return _Latest(self._stream(role, topic)) if topic else None

    def _check_camera(self) -> str:
        """Check the camera info (or the map's intrinsics) against the scenario's camera."""
        topic = self.tm.camera_info_topic
        if topic:
            st = _Stream(self.path, "camera_info_topic", topic)
            try:
                first = st.next()
            finally:
                st.close()
            if first is None:
                raise LogError(f"{self.path}: topic {topic} (camera_info_topic) has no messages")
            m = first[1]
            k = np.asarray(m.k if hasattr(m, "k") else m.K, dtype=float)  # ROS 2 / ROS 1
            check_camera(self.sc, topic, int(m.width), int(m.height), float(k[0]), float(k[4]))
            return f"camera info on {topic}"
        intr = self.tm.intrinsics
        if intr is not None:
            check_camera(self.sc, f"{self.tm.where} (intrinsics table)", intr.width, intr.height,
                         intr.focal_px, intr.focal_px)
            return f"intrinsics table of {self.tm.where}"
        return "unchecked (no camera info topic, no intrinsics table)"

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
            events.append(f"missing_frame: step {k}: no {self.facts.image_topic} frame within "
                          f"dt/2 before {t} ns ({age})")
        image, decode_ms = None, 0.0
        if fresh and need_image and cur is not None:
            t_start = time.perf_counter()
            image = decode_frame(cur[1])
            decode_ms = (time.perf_counter() - t_start) * 1e3
            self.frames_decoded += 1
            if image is None:
                events.append(f"bad_image: step {k}: the {cur[1].__msgtype__} frame stamped "
                              f"{cur[0]} ns does not decode")
        return Observation(k=k, t_ns=k * self.dt_ns, image=image, decode_ms=decode_ms,
                           events=tuple(events))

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
                "t0_ns": self.t0, "camera_check": self.facts.camera_check}

    def close(self) -> None:
        for st in self._streams:
            st.close()
        self._streams.clear()


def check_camera(sc: Scenario, where: str, width: int, height: int, fx: float,
                 fy: float) -> None:
    """A :class:`ConfigError` unless the size [px] matches and both focal lengths [px] are
    within 1 px of the scenario's ``camera.focal_px``."""
    cam = sc.camera
    size_ok = (width, height) == (cam.width, cam.height)
    focal_ok = all(math.isfinite(f) and abs(f - cam.focal_px) <= _FOCAL_TOL_PX for f in (fx, fy))
    if size_ok and focal_ok:
        return
    raise ConfigError(f"{where}: camera {width}x{height} px, focal {fx:g}/{fy:g} px does not "
                      f"match scenario '{sc.name}' camera {cam.width}x{cam.height} px, focal "
                      f"{cam.focal_px:g} px (tolerance {_FOCAL_TOL_PX:g} px)")


def _scenario(args: argparse.Namespace, overrides: dict[str, dict[str, Any]],
              tm: TopicMap) -> tuple[Scenario, list[str]]:
    """The scenario for a bag: ``--scenario``, the overrides, and the map's ``dt`` [s]."""
    path = getattr(args, "scenario", None)
    if not path:
        raise ConfigError("a real robot's bag needs --scenario")
    sc = load_scenario(path)
    sc = sc.replace(**overrides) if overrides else sc
    notes: list[str] = []
    if tm.dt > 0 and tm.dt != sc.mpc.dt:
        notes.append(f"step length dt = {tm.dt:g} s from {tm.where} (the scenario has "
                     f"{sc.mpc.dt:g} s): the MPC predicts with the bag's dt")
        sc = sc.replace(mpc={"dt": tm.dt})
    return sc, notes


def replay_bag(
    path: str | Path,
    args: argparse.Namespace,
    overrides: dict[str, dict[str, Any]],
    sinks: tuple[Sink, ...] = (),
) -> ReplayResult:
    """Shadow-replay a real robot's bag with ``args.scenario`` (see the module docstring)."""
    plant_flag = getattr(args, "plant", "auto") or "auto"
    if plant_flag not in ("auto", "log"):
        raise ConfigError(f"--plant {plant_flag} needs one of our logs; a real robot's bag "
                          "replays on its recorded frames (--plant log)")
    tm = topic_map_from_args(args)
    sc, notes = _scenario(args, overrides, tm)
    plant = BagPlant(path, sc, tm, sc.mpc.dt)
    try:
        engine = build_engine(sc, build_scene(sc))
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
    notes += _notes(sc, plant, result)
    return ReplayResult(str(path), sc.trigger.policy, "unknown (real robot)", "log", result,
                        None, None, notes, output)


def _notes(sc: Scenario, plant: BagPlant, result: RunResult) -> list[str]:
    f = plant.facts
    return [
        f"shadow replay of a real robot's bag: the camera moved as recorded, so policy "
        f"{sc.trigger.policy}'s trigger counts, d and errors are what it computes on those "
        "frames, not what it would do in closed loop; no ground truth (errors are from the "
        "tracked features), no reproduction verdict",
        f"frames from {f.image_topic} ({f.frames} messages, {plant.frames_decoded} decoded), "
        f"one step every {sc.mpc.dt:g} s from the first frame; camera {f.camera_check}",
    ]


def _trace_writer(args: argparse.Namespace, sc: Scenario, plant: BagPlant) -> LogWriter | None:
    """The replay trace writer of ``-o/--output`` (a frameless stibvs log), or None."""
    output = getattr(args, "output", None)
    if not output:
        return None
    info = {k: str(v) for k, v in plant.info().items() if k != "plant"}
    return trace_writer(output, bool(getattr(args, "force", False)), sc, str(plant.path),
                        "log", info)
