"""Export one of our logs as a ROS 1 bag or a ROS 2 bag (a tool for tests, and for users
who want to try the real-robot bag path of ``stibvs-replay``).

Every logged frame becomes a raw ``sensor_msgs/msg/Image`` (``bgr8``, or ``mono8`` for a
mono frame) on ``/camera/image`` with its ``sensor_msgs/msg/CameraInfo`` on
``/camera/camera_info``, and every step's commanded twist a
``geometry_msgs/msg/TwistStamped`` on ``/cmd/twist``. Header stamps and bag timestamps
are the step's ``t_ns`` [ns]. The topic map for the exported bag is written next to it
(``OUT.topics.toml``) and returned.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from replay.config.camera import CameraModel, pinhole
from replay.config.topicmap import TopicMap
from replay.errors import LogError
from replay.log import decode_image, open_log
from replay.log.provenance import logged_scenario
from replay.se3 import quat_from_matrix

if TYPE_CHECKING:  # rosbags' type of its generated message classes
    from rosbags.typesys.store import MsgType

T_IMAGE = "/camera/image"
T_INFO = "/camera/camera_info"
T_TWIST = "/cmd/twist"
_TYPES = {T_IMAGE: "sensor_msgs/msg/Image", T_INFO: "sensor_msgs/msg/CameraInfo",
          T_TWIST: "geometry_msgs/msg/TwistStamped"}
_ROS1_INFO_KEYS = {"d": "D", "k": "K", "r": "R", "p": "P"}


class BagMessages:
    """Builds the exported messages in one typestore (ROS 1 or ROS 2 field names)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.ts: Typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.t = self.ts.types
        self.seq = 0

    def serialize(self, msg: MsgType) -> bytes:
        typ = msg.__msgtype__
        raw = self.ts.serialize_ros1(msg, typ) if self.ros1 else self.ts.serialize_cdr(msg, typ)
        return bytes(raw)

    def header(self, t_ns: int, frame: str) -> MsgType:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000,
                                                      nanosec=t_ns % 1_000_000_000)
        if self.ros1:
            self.seq += 1
            return self.t["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def image(self, img: NDArray[np.uint8], t_ns: int) -> MsgType:
        h, w = img.shape[:2]
        ch = 1 if img.ndim == 2 else 3
        return self.t[_TYPES[T_IMAGE]](
            header=self.header(t_ns, "camera"), height=h, width=w,
            encoding="mono8" if ch == 1 else "bgr8", is_bigendian=0, step=w * ch,
            data=np.ascontiguousarray(img, dtype=np.uint8).reshape(-1))

    def compressed(self, data: bytes, fmt: str, t_ns: int) -> MsgType:
        return self.t["sensor_msgs/msg/CompressedImage"](
            header=self.header(t_ns, "camera"), format=fmt,
            data=np.frombuffer(data, dtype=np.uint8))

    def camera_info(self, cam: CameraModel, t_ns: int) -> MsgType:
        """The ``CameraInfo`` of ``cam`` (model ``none`` is written as plumb_bob zeros)."""
        fx, fy, (cx, cy) = cam.fx, cam.fy, cam.principal
        model = "plumb_bob" if cam.model == "none" else cam.model
        d = np.asarray(cam.dist, dtype=float) if cam.model != "none" else np.zeros(5)
        arrays = {"d": d, "k": np.asarray(cam.k, dtype=float),
                  "r": np.eye(3).reshape(-1),
                  "p": np.array([fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])}
        if self.ros1:
            arrays = {_ROS1_INFO_KEYS[k]: v for k, v in arrays.items()}
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                         width=0, do_rectify=False)
        return self.t[_TYPES[T_INFO]](header=self.header(t_ns, "camera"), height=cam.height,
                                      width=cam.width, distortion_model=model, binning_x=0,
                                      binning_y=0, roi=roi, **arrays)

    def pose(self, t: ArrayLike, t_ns: int, frame: str = "world") -> MsgType:
        """A ``PoseStamped`` of the 4x4 pose ``t`` [m] in ``frame``."""
        m = np.asarray(t, dtype=np.float64)
        q = quat_from_matrix(m)
        x, y, z = (float(c) for c in m[:3, 3])
        pos = self.t["geometry_msgs/msg/Point"](x=x, y=y, z=z)
        qx, qy, qz, qw = (float(c) for c in q)
        ori = self.t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
        return self.t["geometry_msgs/msg/PoseStamped"](
            header=self.header(t_ns, frame),
            pose=self.t["geometry_msgs/msg/Pose"](position=pos, orientation=ori))

    def twist(self, v: ArrayLike, t_ns: int) -> MsgType:
        a = np.asarray(v, dtype=np.float64).reshape(6)
        vec = self.t["geometry_msgs/msg/Vector3"]
        tw = self.t["geometry_msgs/msg/Twist"](linear=vec(x=a[0], y=a[1], z=a[2]),
                                               angular=vec(x=a[3], y=a[4], z=a[5]))
        return self.t[_TYPES[T_TWIST]](header=self.header(t_ns, "camera"), twist=tw)


Put = Callable[[str, int, bytes], None]


def _copy_steps(mcap_path: Path, msgs: BagMessages, put: Put,
                drop: Callable[[int], bool]) -> tuple[int, int]:
    """Write every step of the log through ``put``; returns (steps, frames written)."""
    reader = open_log(mcap_path)
    cam = logged_scenario(reader).camera
    info = pinhole(cam.width, cam.height, cam.focal_px)
    steps = frames = 0
    for step in reader.iter_steps():
        t_ns = step.t_ns
        img = decode_image(step)
        if img is not None and not drop(step.k):
            put(T_IMAGE, t_ns, msgs.serialize(msgs.image(img, t_ns)))
            put(T_INFO, t_ns, msgs.serialize(msgs.camera_info(info, t_ns)))
            frames += 1
        put(T_TWIST, t_ns, msgs.serialize(msgs.twist(step.record.command, t_ns)))
        steps += 1
    return steps, frames


def open_writer(out: Path, kind: str) -> tuple[Writer1 | Writer2, BagMessages]:
    """An opened rosbags writer for ``kind`` (``ros1``, ``ros2-sqlite3``, ``ros2-mcap``)
    and the message builder of its ROS version."""
    if kind == "ros1":
        w1 = Writer1(out)
        w1.open()
        return w1, BagMessages(ros1=True)
    plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
    w2 = Writer2(out, version=9, storage_plugin=plugin)
    w2.open()
    return w2, BagMessages(ros1=False)


def _write_ros1(mcap_path: Path, out: Path, drop: Callable[[int], bool]) -> None:
    msgs = BagMessages(ros1=True)
    with Writer1(out) as w:
        conns = {t: w.add_connection(t, typ, typestore=msgs.ts) for t, typ in _TYPES.items()}
        _copy_steps(mcap_path, msgs, _putter(w, conns), drop)


def _write_ros2(mcap_path: Path, out: Path, drop: Callable[[int], bool], storage: str) -> None:
    msgs = BagMessages(ros1=False)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer2(out, version=9, storage_plugin=plugin) as w:
        conns = {t: w.add_connection(t, typ, typestore=msgs.ts) for t, typ in _TYPES.items()}
        _copy_steps(mcap_path, msgs, _putter(w, conns), drop)


def _putter(w: Writer1 | Writer2, conns: dict[str, Connection]) -> Put:
    def put(topic: str, t_ns: int, data: bytes) -> None:
        w.write(conns[topic], t_ns, data)

    return put


def export_bag(
    mcap_path: str | Path,
    out_path: str | Path,
    kind: Literal["ros1", "ros2"],
    *,
    storage: Literal["sqlite3", "mcap"] = "sqlite3",
    drop_every: int = 0,
) -> TopicMap:
    """Export our log ``mcap_path`` to a ROS 1 bag file or a ROS 2 bag folder ``out_path``.

    ``storage`` is the ROS 2 storage plugin; ``drop_every = n > 0`` leaves out the frame
    of every n-th step (k % n == n - 1), to test missing frames. Writes and returns the
    topic map (``out_path + ".topics.toml"``). Faults are :class:`LogError`.
    """
    src, out = Path(mcap_path), Path(out_path)
    if kind not in ("ros1", "ros2"):
        raise LogError(f"{out}: bag kind {kind!r} is not ros1 or ros2")
    if out.exists():
        raise LogError(f"{out}: exists, not overwriting")
    if kind == "ros1" and out.suffix != ".bag":
        raise LogError(f"{out}: a ROS 1 bag must be named *.bag (readers go by the suffix)")

    def drop(k: int) -> bool:
        return drop_every > 0 and k % drop_every == drop_every - 1

    try:
        if kind == "ros1":
            _write_ros1(src, out, drop)
        else:
            _write_ros2(src, out, drop, storage)
    except LogError:
        raise
    except Exception as err:  # rosbags writer faults are wrapped here
        raise LogError(f"{out}: cannot write the bag: {type(err).__name__}: {err}") from err
    dt = float(logged_scenario(open_log(src)).mpc.dt)
    tm = TopicMap(image_topic=T_IMAGE, camera_info_topic=T_INFO, twist_topic=T_TWIST, dt=dt,
                  where=f"{out}.topics.toml")
    Path(f"{out}.topics.toml").write_text(tm.to_toml(), encoding="utf-8")
    return tm
