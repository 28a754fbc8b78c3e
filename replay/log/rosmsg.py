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


class CameraSize(Message, Protocol):
    """The fields ROS 1 and ROS 2 camera infos share."""

    header: Header
    height: int  # [px]
    width: int  # [px]
    distortion_model: str


class CameraInfo(CameraSize, Protocol):
    """``sensor_msgs/msg/CameraInfo`` (ROS 2 field names)."""

    d: NDArray[np.float64]
    k: NDArray[np.float64]  # 3x3 row-major [px]


class CameraInfo1(CameraSize, Protocol):
    """``sensor_msgs/CameraInfo`` of a ROS 1 bag: the matrices in capitals."""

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


class JointState(Message, Protocol):
    """``sensor_msgs/msg/JointState`` [rad, rad/s]."""

    header: Header
    name: list[str]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]


# --- stibvs' own messages (replay/log/msg/*.msg) ----------------------------------------


class OwnMsg(Message, Protocol):
    """One of stibvs' own messages: each names its step."""

    header: Header
    k: int  # step index


class StepMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Step``: one control step; the other messages of the step come
    before it in the log."""

    header: Header
    k: int
    t_ns: int  # [ns]
    triggered: bool
    frame_used: bool
    has_truth: bool
    true_features: NDArray[np.float64]  # (2n) [px]
    true_depths: NDArray[np.float64]  # (n) [m]
    t_wc: NDArray[np.float64]  # (16) row-major 4x4 [m]
    t_wt: NDArray[np.float64]  # (16) row-major 4x4 [m]
    has_applied: bool
    has_achieved: bool
    has_power: bool
    power_w: float  # [W]
    decode_ms: float  # [ms]


class FeaturesMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Features``: the VTA's output and what the MPC used."""

    header: Header
    k: int
    has_track: bool
    features: NDArray[np.float64]  # (2n) [px]
    valid: NDArray[np.bool_]  # (n)
    status: str
    ms: float  # [ms]
    cpu_ms: float  # [ms]
    has_measured: bool
    measured: NDArray[np.float64]  # (2n) [px]
    has_depths: bool
    depths: NDArray[np.float64]  # (n) [m]


class PlanMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Plan``: one OCP (9a)-(9d) solve."""

    header: Header
    k: int
    horizon: int
    input_dim: int
    state_dim: int
    inputs: NDArray[np.float64]  # (N*input_dim) row-major [m/s, rad/s]
    states: NDArray[np.float64]  # ((N+1)*state_dim) row-major [px]
    cost: float
    cost_nominal: float
    success: bool
    status: str
    iterations: int
    solve_ms: float  # [ms]
    cpu_ms: float  # [ms]
    terminal_active: bool
    terminal_met: bool
    terminal_value: float
    fallback: str
    backend: str


class TriggerMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Trigger``: the trigger decision and the terms of (19)."""

    header: Header
    k: int
    d: int  # [steps]
    policy: str
    certified: bool
    d_largest: int  # [steps]
    d_first: int  # [steps]
    ties: int
    has_terms: bool
    terms_d: NDArray[np.int64]  # [steps]
    l_q: NDArray[np.float64]
    l_s: NDArray[np.float64]
    l_p: NDArray[np.float64]
    ce_term: NDArray[np.float64]
    rhs: NDArray[np.float64]
    margin: NDArray[np.float64]
    holds: NDArray[np.bool_]


class ComputeMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Compute``: the step's compute times [ms]."""

    header: Header
    k: int
    vta_ms: float
    vta_cpu_ms: float
    mpc_ms: float
    mpc_cpu_ms: float
    encode_ms: float
    decode_ms: float


class EventMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Event``: one event of a step."""

    header: Header
    k: int
    kind: str
    has_detail: bool
    detail: str


class CertificateMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Certificate``: the certified policy's certificate of a trigger."""

    d: int  # [steps]
    phase: str  # "approach", "hold" or "rest"
    bound: str  # what limited d
    error_px: float  # [px]
    eps_trk: float  # [px]
    eps_hold: float  # [px]
    model: str  # digest of the xi model
    beta: NDArray[np.float64]  # tube radius, j = 0..d [px]
    cf: NDArray[np.float64]  # C_f(j), j = 0..d-1
    xi: NDArray[np.float64]  # xi_bar(V_j) [px]
    margin: NDArray[np.float64]  # [cost units]
    image_slack: NDArray[np.float64]  # [px]


class ActuationMsg(OwnMsg, Protocol):
    """``stibvs_msgs/msg/Actuation``: the plant's realised twists of a trigger's plan."""

    horizon: int  # m, the inputs answered for
    realised: NDArray[np.float64]  # (m*6) [m/s, rad/s]
