"""Hand-written CDR decoders for the standard messages a replay reads every step.

rosbags decodes any message from its definition (its generated code builds nested
dataclasses field by field, which would be most of a step's read time). The log plant
needs little of the standard messages it reads every step: the frame's size, encoding
and bytes (``sensor_msgs/msg/Image``), the image size (``sensor_msgs/msg/CameraInfo``),
the six numbers of a ``geometry_msgs/msg/TwistStamped`` and the names, positions and
velocities of a ``sensor_msgs/msg/JointState`` (which the writer also encodes here, for
the same reason).
These are read here with ``struct`` from the little-endian CDR (the encapsulation our
writer and rosbags write); any other encapsulation returns None and rosbags decodes the
message. The frame bytes are a view of the message, never a copy.

CDR layout (OMG CDR, ROS 2 ``rmw`` profile): a 4-byte encapsulation header, then each
field aligned to its own size from the end of the header; a string is a uint32 length
(including the NUL) and its bytes; a ``uint8[]`` a uint32 count and its bytes. Every
message here starts with ``std_msgs/Header``: int32 sec, uint32 nanosec, string frame_id.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from replay.log import schema as s

CDR_LE = b"\x00\x01\x00\x00"  # CDR, little endian
_U32 = struct.Struct("<I")
_U32X2 = struct.Struct("<II")
_TWIST = struct.Struct("<6d")
_POSE = struct.Struct("<7d")


class CdrError(ValueError):
    """A message shorter than its fields say."""


@dataclass(frozen=True)
class RawFrame:
    """What a replay reads of a ``sensor_msgs/msg/Image``; ``data`` views the message."""

    __msgtype__: ClassVar[str] = s.IMAGE
    height: int  # [px]
    width: int  # [px]
    encoding: str
    is_bigendian: int
    step: int  # [bytes]
    data: NDArray[np.uint8]


@dataclass(frozen=True)
class ImageSize:
    """What a replay reads of a ``sensor_msgs/msg/CameraInfo``."""

    __msgtype__: ClassVar[str] = s.CAMERA_INFO
    height: int  # [px]
    width: int  # [px]


@dataclass(frozen=True)
class Twist6:
    """A ``geometry_msgs/msg/TwistStamped`` as ``[T; w]`` [m/s, rad/s]."""

    __msgtype__: ClassVar[str] = s.TWIST_STAMPED
    vector: tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class Joints:
    """A ``sensor_msgs/msg/JointState``: names, positions, velocities, efforts."""

    __msgtype__: ClassVar[str] = s.JOINT_STATE
    name: tuple[str, ...]
    position: NDArray[np.float64]  # [m or rad]
    velocity: NDArray[np.float64]  # [m/s or rad/s]
    effort: NDArray[np.float64]  # [N or N m]


def _align(pos: int, n: int) -> int:
    """``pos`` [bytes from the encapsulation header's end] rounded up to a multiple of n."""
    return pos + (-pos) % n


def _after_header(buf: memoryview) -> int:
    """The offset [bytes, from the start of ``buf``] after the ``std_msgs/Header``."""
    n: int = _U32.unpack_from(buf, 4 + 8)[0]  # frame_id length, after sec and nanosec
    return 4 + 12 + n


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    """The string at ``pos`` (aligned) and the offset after it."""
    pos = 4 + _align(pos - 4, 4)
    (n,) = _U32.unpack_from(buf, pos)
    end = pos + 4 + n
    if end > len(buf):
        raise CdrError(f"a string of {n} bytes runs past the message's {len(buf)}")
    return bytes(buf[pos + 4:end - 1]).decode("utf-8"), end


def image(buf: memoryview) -> RawFrame:
    """A ``sensor_msgs/msg/Image``."""
    pos = 4 + _align(_after_header(buf) - 4, 4)
    height, width = _U32X2.unpack_from(buf, pos)
    encoding, pos = _string(buf, pos + 8)
    big = buf[pos]
    pos = 4 + _align(pos + 1 - 4, 4)
    step, n = _U32X2.unpack_from(buf, pos)
    if pos + 8 + n > len(buf):
        raise CdrError(f"an image of {n} bytes runs past the message's {len(buf)}")
    data = np.frombuffer(buf, dtype=np.uint8, count=n, offset=pos + 8)
    return RawFrame(int(height), int(width), encoding, int(big), int(step), data)


def camera_size(buf: memoryview) -> ImageSize:
    """The ``height`` and ``width`` of a ``sensor_msgs/msg/CameraInfo``."""
    height, width = _U32X2.unpack_from(buf, 4 + _align(_after_header(buf) - 4, 4))
    return ImageSize(int(height), int(width))


def twist(buf: memoryview) -> Twist6:
    """A ``geometry_msgs/msg/TwistStamped``."""
    values = _TWIST.unpack_from(buf, 4 + _align(_after_header(buf) - 4, 8))
    return Twist6(values)


def _doubles(buf: memoryview, pos: int) -> tuple[NDArray[np.float64], int]:
    """The ``float64[]`` at ``pos`` (its count aligned to 4, its values to 8)."""
    pos = 4 + _align(pos - 4, 4)
    (n,) = _U32.unpack_from(buf, pos)
    pos = 4 + _align(pos + 4 - 4, 8) if n else pos + 4
    end = pos + 8 * n
    if end > len(buf):
        raise CdrError(f"{n} doubles run past the message's {len(buf)} bytes")
    return np.frombuffer(buf, dtype="<f8", count=n, offset=pos).astype(np.float64), end


def joints(buf: memoryview) -> Joints:
    """A ``sensor_msgs/msg/JointState``."""
    pos = 4 + _align(_after_header(buf) - 4, 4)
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    names = []
    for _ in range(n):
        name, pos = _string(buf, pos)
        names.append(name)
    position, pos = _doubles(buf, pos)
    velocity, pos = _doubles(buf, pos)
    effort, _ = _doubles(buf, pos)
    return Joints(tuple(names), position, velocity, effort)


Decoded = RawFrame | ImageSize | Twist6 | Joints
#: message type -> its decoder here
DECODERS: dict[str, Callable[[memoryview], Decoded]] = {
    s.IMAGE: image,
    s.CAMERA_INFO: camera_size,
    s.TWIST_STAMPED: twist,
    s.JOINT_STATE: joints,
}


def decode(msgtype: str, data: bytes | memoryview) -> Decoded | None:
    """The message decoded here, or None when this module has no decoder for the type or
    the encapsulation is not little-endian CDR (rosbags then decodes it). A message
    shorter than its fields raise :class:`CdrError` (or ``struct.error``)."""
    fn = DECODERS.get(msgtype)
    if fn is None:
        return None
    buf = memoryview(data)
    if buf[:4] != CDR_LE:
        return None
    return fn(buf)


def _header_bytes(t_ns: int, frame: str) -> bytes:
    """The encapsulation header and a ``std_msgs/Header`` (stamp from ``t_ns`` [ns])."""
    name = frame.encode("utf-8") + b"\x00"
    sec, nsec = divmod(t_ns, 1_000_000_000)
    return CDR_LE + struct.pack("<iII", sec, nsec, len(name)) + name


def _padded(head: bytes, n: int) -> bytes:
    """``head`` padded so the next field (of alignment ``n``) starts aligned."""
    return head + b"\x00" * ((-(len(head) - 4)) % n)


def twist_stamped(t_ns: int, frame: str, values: tuple[float, ...]) -> bytes:
    """A ``geometry_msgs/msg/TwistStamped`` of ``values`` = ``[T; w]`` [m/s, rad/s]
    (byte for byte what rosbags serialises)."""
    return _padded(_header_bytes(t_ns, frame), 8) + _TWIST.pack(*values)


def pose_stamped(t_ns: int, frame: str, position: tuple[float, ...],
                 quaternion: tuple[float, ...]) -> bytes:
    """A ``geometry_msgs/msg/PoseStamped``: position [m], quaternion (x, y, z, w)."""
    return _padded(_header_bytes(t_ns, frame), 8) + _POSE.pack(*position, *quaternion)


def _doubles_bytes(out: bytearray, values: NDArray[np.float64]) -> None:
    """Append a ``float64[]`` to ``out`` (which starts with the encapsulation header)."""
    out += b"\x00" * ((-(len(out) - 4)) % 4) + _U32.pack(values.size)
    if values.size:
        out += b"\x00" * ((-(len(out) - 4)) % 8) + values.astype("<f8").tobytes()


def joint_state(t_ns: int, frame: str, names: tuple[str, ...], position: NDArray[np.float64],
                velocity: NDArray[np.float64], effort: NDArray[np.float64]) -> bytes:
    """A ``sensor_msgs/msg/JointState`` (byte for byte what rosbags serialises)."""
    out = bytearray(_header_bytes(t_ns, frame))
    out += b"\x00" * ((-(len(out) - 4)) % 4) + _U32.pack(len(names))
    for name in names:
        raw = name.encode("utf-8") + b"\x00"
        out += b"\x00" * ((-(len(out) - 4)) % 4) + _U32.pack(len(raw)) + raw
    for values in (position, velocity, effort):
        _doubles_bytes(out, np.asarray(values, dtype=np.float64).reshape(-1))
    return bytes(out)
