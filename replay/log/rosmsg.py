"""The fields stibvs reads (and writes) of ROS messages, as Protocols.

rosbags' message classes are dataclasses generated at run time from the message
definitions (``Typestore.types["sensor_msgs/msg/Image"]``), so they have no static type;
these Protocols name the attributes the code uses, one per message kind. Field names are
the ROS 2 ones (rosbags gives ROS 1 bags the same names, except CameraInfo's matrices:
:class:`CameraInfo1`). Units are ROS's: stamps [s] + [ns], twists [m/s, rad/s], poses [m].
"""

from __future__ import annotations

from typing import ClassVar, Protocol, TypeAlias

import numpy as np
from numpy.typing import NDArray


class Message(Protocol):
    """A message of any kind: rosbags' classes carry their type name."""

    __msgtype__: ClassVar[str]


class Time(Protocol):
    """``builtin_interfaces/msg/Time``."""

    sec: int
    nanosec: int


class Header(Protocol):
    """``std_msgs/msg/Header``."""

    stamp: Time
    frame_id: str


class Image(Message, Protocol):
    """``sensor_msgs/msg/Image``: a raw frame, rows of ``step`` bytes."""

    header: Header
    height: int  # [px]
    width: int  # [px]
    encoding: str  # "bgr8", "mono8", ...
    is_bigendian: int
    step: int  # [bytes]
    data: NDArray[np.uint8]


class CompressedImage(Message, Protocol):
    """``sensor_msgs/msg/CompressedImage``: a JPEG or PNG frame."""

    header: Header
    format: str  # "jpeg", "png", "rgb8; jpeg compressed bgr8"
    data: NDArray[np.uint8]


#: a frame message of an image topic
Frame: TypeAlias = Image | CompressedImage


class CameraInfo(Message, Protocol):
    """``sensor_msgs/msg/CameraInfo`` (ROS 2 field names)."""

    header: Header
    height: int  # [px]
    width: int  # [px]
    distortion_model: str
    d: NDArray[np.float64]
    k: NDArray[np.float64]  # 3x3 row-major [px]


class CameraInfo1(Message, Protocol):
    """``sensor_msgs/CameraInfo`` of a ROS 1 bag: the matrices in capitals."""

    header: Header
    height: int  # [px]
    width: int  # [px]
    distortion_model: str
    D: NDArray[np.float64]
    K: NDArray[np.float64]  # 3x3 row-major [px]


class Vector3(Protocol):
    """``geometry_msgs/msg/Vector3``."""

    x: float
    y: float
    z: float


class Twist(Protocol):
    """``geometry_msgs/msg/Twist`` [m/s, rad/s]."""

    linear: Vector3
    angular: Vector3


class TwistStamped(Message, Protocol):
    """``geometry_msgs/msg/TwistStamped``."""

    header: Header
    twist: Twist


class Point(Protocol):
    """``geometry_msgs/msg/Point`` [m]."""

    x: float
    y: float
    z: float


class Quaternion(Protocol):
    """``geometry_msgs/msg/Quaternion``."""

    x: float
    y: float
    z: float
    w: float


class Pose(Protocol):
    """``geometry_msgs/msg/Pose``."""

    position: Point
    orientation: Quaternion


class PoseStamped(Message, Protocol):
    """``geometry_msgs/msg/PoseStamped``."""

    header: Header
    pose: Pose
