"""Message types of the stibvs log: the standard ROS 2 types it uses, the project types
(``replay/log/msg/*.msg``, package ``stibvs_msgs``) and the topic map.

The project types are registered once in a rosbags typestore built on the ROS 2 Humble
store; :func:`typestore` returns it and :func:`msgdef` the ``ros2msg`` schema text that the
writer embeds so that any reader (rosbags' ``AnyReader``, ``mcap_ros2``, Foxglove) can
decode the messages without this package.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from functools import cache, lru_cache
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, cast, get_args

from rosbags.interfaces import Nodetype
from rosbags.interfaces.typing import Basename
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from replay.cache import cache_dir, write_atomic

if TYPE_CHECKING:
    from rosbags.interfaces.typing import BaseDesc, FieldDesc, NameDesc, Typesdict

FORMAT_VERSION = "1"
PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "stibvs"
PARTIAL_SUFFIX = ".partial"

# metadata keys the writer fills in itself (the caller adds the rest)
META_FORMAT = "format_version"
META_SCENARIO = "scenario_toml"
ATTACH_SCENARIO = "scenario.toml"
ATTACH_URDF = "youbot.urdf"

PACKAGE = "stibvs_msgs"
MSG_DIR = Path(__file__).resolve().parent / "msg"

# standard types
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
HEADER = "std_msgs/msg/Header"

# project types
STEP = f"{PACKAGE}/msg/Step"
FEATURES = f"{PACKAGE}/msg/Features"
PLAN = f"{PACKAGE}/msg/Plan"
TRIGGER = f"{PACKAGE}/msg/Trigger"
COMPUTE = f"{PACKAGE}/msg/Compute"
EVENT = f"{PACKAGE}/msg/Event"
CERTIFICATE = f"{PACKAGE}/msg/Certificate"
ACTUATION = f"{PACKAGE}/msg/Actuation"
PROJECT_TYPES = (STEP, FEATURES, PLAN, TRIGGER, COMPUTE, EVENT, CERTIFICATE, ACTUATION)

# topics
T_IMAGE_PNG = "/camera/image/compressed"
T_IMAGE_RAW = "/camera/image"
T_CAMERA_INFO = "/camera/camera_info"
T_CAMERA_POSE = "/truth/camera_pose"
T_TARGET_POSE = "/truth/target_pose"
T_JOINTS = "/joint_states"
T_CMD = "/cmd/twist"
T_RECEIVED = "/cmd/received"
T_ACHIEVED = "/truth/achieved_twist"
T_STEP = "/stibvs/step"
T_FEATURES = "/stibvs/features"
T_PLAN = "/stibvs/plan"
T_TRIGGER = "/stibvs/trigger"
T_COMPUTE = "/stibvs/compute"
T_EVENTS = "/stibvs/events"
T_CERTIFICATE = "/stibvs/certificate"  # only at certified-policy triggers (newer logs)
T_MONITOR = "/stibvs/monitor"  # the event policy's monitor between triggers (Features)
T_ACTUATION = "/stibvs/actuation"  # realised twists of a plan (trigger.actuation = "plant")
T_ACTUATION_REST = "/stibvs/actuation/rest"  # those of V = 0 near the goal (Actuation)
#: the OCP's map from the commanded to the realised twist at a trigger (mpc.actuation =
#: "plant"): an Actuation message of 6 rows, row i the i-th row of M
T_ACTUATION_MAP = "/stibvs/actuation/map"
#: the joint rates per unit twist at a trigger, whose limits are rows of the OCP
#: (the realisable set with mpc.joint_rate_limits): an Actuation message of one row per joint
T_ACTUATION_RATES = "/stibvs/actuation/rates"

#: topic -> message type, in the order the writer publishes within one step
#: (``/stibvs/step`` is last: a step is complete once its step message is read)
TOPICS: dict[str, str] = {
    T_IMAGE_PNG: COMPRESSED_IMAGE,
    T_IMAGE_RAW: IMAGE,
    T_CAMERA_INFO: CAMERA_INFO,
    T_CAMERA_POSE: POSE_STAMPED,
    T_TARGET_POSE: POSE_STAMPED,
    T_JOINTS: JOINT_STATE,
    T_CMD: TWIST_STAMPED,
    T_RECEIVED: TWIST_STAMPED,
    T_ACHIEVED: TWIST_STAMPED,
    T_FEATURES: FEATURES,
    T_MONITOR: FEATURES,
    T_PLAN: PLAN,
    T_ACTUATION: ACTUATION,
    T_ACTUATION_REST: ACTUATION,
    T_ACTUATION_MAP: ACTUATION,
    T_ACTUATION_RATES: ACTUATION,
    T_TRIGGER: TRIGGER,
    T_CERTIFICATE: CERTIFICATE,
    T_COMPUTE: COMPUTE,
    T_EVENTS: EVENT,
    T_STEP: STEP,
}

FRAME_WORLD = "world"
FRAME_CAMERA = "camera"


#: the standard types of the log, their definitions (with dependencies) in ``msg/std/``
STANDARD_TYPES = (COMPRESSED_IMAGE, IMAGE, CAMERA_INFO, POSE_STAMPED, TWIST_STAMPED,
                  JOINT_STATE)


def msg_texts() -> list[tuple[str, str]]:
    """(type name, ``.msg`` text) of every type of the log: the standard ones from their
    ROS 2 Humble definitions in ``msg/std/``, then the ``stibvs_msgs`` types."""
    out = [(name, (MSG_DIR / "std" / f"{name.replace('/msg/', '__')}.msg").read_text("utf-8"))
           for name in STANDARD_TYPES]
    out += [(name, (MSG_DIR / f"{name.rsplit('/', 1)[1]}.msg").read_text(encoding="utf-8"))
            for name in PROJECT_TYPES]
    return out


def parsed_types() -> Typesdict:
    """``get_types_from_msg`` of every :func:`msg_texts` entry, merged; parsed once per
    set of texts and rosbags version and kept in the cache directory as JSON (the parse
    takes 45 ms, a fifth of opening a log). The file holds data only: it is read back
    field by field into the shapes the parse gives (:func:`types_from_json`), and a file
    that does not have them is parsed again and replaced."""
    texts = msg_texts()
    key = hashlib.sha256("\0".join([metadata.version("rosbags")] + [f"{n}\0{t}" for n, t in texts])
                         .encode()).hexdigest()[:24]
    path = cache_dir() / f"msgtypes-{key}.json"
    try:
        return types_from_json(json.loads(path.read_bytes()))
    except (OSError, ValueError, TypeError, KeyError, IndexError):
        pass
    types: Typesdict = {}
    for name, text in texts:
        types.update(get_types_from_msg(text, name))
    with contextlib.suppress(OSError):  # a read-only cache: parse again next time
        write_atomic(path, json.dumps(types).encode())
    return types


def types_from_json(data: object) -> Typesdict:
    """The parsed types from their JSON form (lists for tuples, numbers for ``Nodetype``):
    ``{name: (constants [(name, type, value)], fields [(name, node)])}``; anything else is
    a ValueError or TypeError."""
    if not isinstance(data, dict) or not data:
        raise ValueError("not a mapping of types")
    out: Typesdict = {}
    for name, (consts, fields) in data.items():
        out[_text(name)] = (
            [(_text(c), _base(t), _scalar(v)) for c, t, v in consts],
            [(_text(f), _node(node)) for f, node in fields])
    return out


def _node(x: object, inner: bool = False) -> FieldDesc:
    """One field's type: ``(NAME, type name)``, ``(BASE, (type, max length))``, or
    ``(ARRAY | SEQUENCE, (element, count))`` of a NAME or BASE element."""
    if not isinstance(x, list) or len(x) != 2:
        raise ValueError(f"{x!r} is not a field type")
    kind, payload = x
    node = Nodetype(_int(kind))
    if node is Nodetype.NAME:
        return Nodetype.NAME, _text(payload)
    if node is Nodetype.BASE:
        return Nodetype.BASE, (_base(payload[0]), _int(payload[1]))
    if inner:
        raise ValueError("an array of arrays")
    elem = cast("BaseDesc | NameDesc", _node(payload[0], inner=True))
    if node is Nodetype.ARRAY:
        return Nodetype.ARRAY, (elem, _int(payload[1]))
    return Nodetype.SEQUENCE, (elem, _int(payload[1]))


def _base(x: object) -> Basename:
    if x not in get_args(Basename):
        raise ValueError(f"{x!r} is not a base type")
    return cast("Basename", x)


def _text(x: object) -> str:
    if not isinstance(x, str):
        raise TypeError(f"{x!r} is not a string")
    return x


def _int(x: object) -> int:
    if not isinstance(x, int) or isinstance(x, bool):
        raise TypeError(f"{x!r} is not an integer")
    return x


def _scalar(x: object) -> bool | int | float | str:
    if not isinstance(x, bool | int | float | str):
        raise TypeError(f"{x!r} is not a constant")
    return x


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The typestore of the log's types (built once from :func:`parsed_types`): the
    standard ones from their ROS 2 Humble definitions in ``msg/std/`` (the text rosbags'
    ``generate_msgdef`` gives for its Humble store, which a test checks; parsing these is
    a sixth of importing that store) and the ``stibvs_msgs`` types."""
    ts = get_typestore(Stores.EMPTY)
    ts.register(parsed_types())
    return ts


@cache
def msgdef(msgtype: str) -> bytes:
    """The ``ros2msg`` schema text of ``msgtype`` (with its dependencies), UTF-8."""
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text.encode("utf-8")
