"""Topic maps: which topics of a real robot's bag the replay reads (format 1, TOML).

Example::

    format = 1
    image_topic = "/camera/color/image_raw"        # required: Image or CompressedImage
    camera_info_topic = "/camera/color/camera_info"  # optional; "" = none (not looked for
                                                    # beside the image topic)
    twist_topic = "/cam/twist"                      # optional: Twist or TwistStamped, the
                                                    # camera twist the robot received [m/s, rad/s]
    pose_topic = "/cam/pose"                        # optional: PoseStamped camera pose in a
                                                    # world frame (ground truth) [m]
    dt = 0.1                                        # optional step length [s], 0 = scenario's

    [intrinsics]                                    # optional, used without camera info
    width = 640
    height = 480
    focal_px = 600.0                # or k = [fx, 0, cx, 0, fy, cy, 0, 0, 1] [px]
    distortion_model = "plumb_bob"  # optional: plumb_bob, rational_polynomial, equidistant
    distortion = [-0.1, 0.01, 0.0, 0.0, 0.0]

    [marker]                                        # optional, for --tracker aruco/apriltag
    dictionary = "DICT_4X4_50"      # a cv2.aruco dictionary ("" = the tracker's default)
    ids = [7]                       # one id (its 4 corners) or four (their centres); [] = any
    size_m = 0.1                    # the marker's side [m] (z* by PnP), 0 = unknown

    [target]                                        # optional, with pose_topic: the marker's
    pose = [0.0, 0.0, 0.0, 3.14159, 0.0, 0.0]       # pose in the pose topic's world frame,
                                                    # [x y z rx ry rz] [m, rad]

A map is validated like a scenario (:mod:`replay.config.validate`, one model per table):
an unknown or missing key, a wrong type or an out-of-range value is a
:class:`ConfigError` naming the file and the key. The CLI flags ``--image-topic``,
``--camera-info-topic``, ``--twist-topic`` and ``--pose-topic`` override the file given by
``--topic-map``, and ``--marker-dict``, ``--marker-id`` and ``--marker-size`` its
``[marker]`` keys (:class:`TopicFlags`, :func:`topic_map_from_flags`).

The twist topic is the camera twist the real robot *received* during each step (camera
frame, ``[T; w]`` as ``/cmd/twist`` of our logs); the pose topic is the camera's pose in
a world frame (the optical frame: x right, y down, z forward), taken as ground truth. The
``[target]`` pose is the marker's frame in that world frame, OpenCV's ArUco convention
(centre of the marker, x right, y up, z out of its face: corners TL ``(-s/2, s/2, 0)``, TR
``(s/2, s/2, 0)``, BR ``(s/2, -s/2, 0)``, BL ``(-s/2, -s/2, 0)``); see
:mod:`replay.plants.bags.truth`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

from pydantic import Field, field_validator, model_validator

from replay.config.camera import MODELS, CameraModel, camera_model
from replay.config.scenario import MarkerTable
from replay.config.validate import (
    FORMAT,
    Table,
    TomlTable,
    dump_toml,
    file_error,
    key_error,
    model_from_dict,
    read_toml,
)
from replay.errors import ConfigError

_TOPIC_KEYS = ("image_topic", "camera_info_topic", "twist_topic", "pose_topic")

Coefficient = Annotated[float, Field(ge=-1e9, le=1e9)]


class Intrinsics(Table):
    """``[intrinsics]``: width, height, and K (``k``) or ``focal_px`` (principal point at
    the image centre), optionally a distortion model and its coefficients."""

    width: int = Field(ge=16, le=8192)  # [px]
    height: int = Field(ge=16, le=8192)  # [px]
    focal_px: float | None = Field(default=None, ge=1.0, le=1e5)  # [px]
    k: tuple[Coefficient, ...] | None = Field(default=None, min_length=9, max_length=9)
    distortion_model: str = "none"
    distortion: tuple[Coefficient, ...] = Field(default=(), max_length=14)

    @field_validator("distortion_model")
    @classmethod
    def _model(cls, v: str) -> str:
        if v not in MODELS:
            raise key_error(f"is not one of {', '.join(MODELS)}")
        return v

    @model_validator(mode="after")
    def _k_or_focal(self) -> Intrinsics:
        if (self.k is None) == (self.focal_px is None):
            raise file_error("give one of 'intrinsics.k' and 'intrinsics.focal_px'")
        return self

    def camera(self, source: str) -> CameraModel:
        """The camera these intrinsics describe (:func:`replay.config.camera.camera_model`)."""
        w, h = self.width, self.height
        if self.k is not None:
            k = list(self.k)
        else:
            f = float(self.focal_px or 0.0)
            k = [f, 0.0, (w - 1) / 2.0, 0.0, f, (h - 1) / 2.0, 0.0, 0.0, 1.0]
        return camera_model(w, h, k, self.distortion_model, list(self.distortion), source)


@dataclass(frozen=True)
class Marker:
    """The ArUco/AprilTag target: dictionary (``""`` = the tracker's default), ids (one:
    its corners; four: their centres; none: the lowest id found) and side [m] (0 = unknown).
    The record of a ``[marker]`` table (:class:`replay.config.scenario.MarkerTable`)."""

    dictionary: str = ""
    ids: tuple[int, ...] = ()
    size_m: float = 0.0

    @classmethod
    def of(cls, table: MarkerTable) -> Marker:
        return cls(table.dictionary, tuple(table.ids), table.size_m)

    def over(self, base: Marker) -> Marker:
        """This marker's keys where given, ``base``'s elsewhere (the topic map over the
        scenario)."""
        return Marker(self.dictionary or base.dictionary, self.ids or base.ids,
                      self.size_m or base.size_m)

    def to_dict(self) -> TomlTable:
        return {"dictionary": self.dictionary, "ids": list(self.ids), "size_m": self.size_m}


class TargetTable(Table):
    """``[target]``: the marker's pose in the pose topic's world frame (module docstring)."""

    pose: tuple[Coefficient, ...] = Field(min_length=6, max_length=6)  # [m, rad]


class TopicMapFile(Table):
    """A topic map file (format 1) as written; :class:`TopicMap` is the record."""

    image_topic: str = Field(min_length=1)
    camera_info_topic: str = ""
    twist_topic: str = ""
    pose_topic: str = ""
    dt: float = Field(default=0.0, ge=0.0, le=10.0)  # [s]
    intrinsics: Intrinsics | None = None
    marker: MarkerTable = MarkerTable()
    target: TargetTable | None = None


@dataclass(frozen=True)
class TopicMap:
    """The topics of a bag the replay reads; ``""`` = not mapped. ``dt`` [s], 0 = the
    scenario's ``mpc.dt``. ``target_pose``: the ``[target]`` pose [m, rad], None = not
    stated. ``where`` names the source (file or flags) for messages."""

    image_topic: str
    camera_info_topic: str = ""
    twist_topic: str = ""
    pose_topic: str = ""
    dt: float = 0.0
    intrinsics: CameraModel | None = None
    marker: Marker = field(default_factory=Marker)
    target_pose: tuple[float, ...] | None = None
    where: str = "topic map"
    no_camera_info: bool = False  # camera_info_topic = "" given: none is looked for

    def to_dict(self) -> TomlTable:
        """The map as TOML-able data (format 1)."""
        d: TomlTable = {"format": FORMAT}
        d.update({k: getattr(self, k) for k in _TOPIC_KEYS})
        d["dt"] = float(self.dt)
        if self.intrinsics is not None:
            i = self.intrinsics
            d["intrinsics"] = {"width": i.width, "height": i.height, "k": list(i.k),
                               "distortion_model": i.model, "distortion": list(i.dist)}
        if self.marker != Marker():
            d["marker"] = self.marker.to_dict()
        if self.target_pose is not None:
            d["target"] = {"pose": [float(x) for x in self.target_pose]}
        return d

    def to_toml(self) -> str:
        """The map as a TOML file's text."""
        return dump_toml(self.to_dict())


def topic_map_from_dict(d: object, where: str) -> TopicMap:
    """Validate plain data (as parsed from TOML) into a :class:`TopicMap`."""
    m = model_from_dict(d, TopicMapFile, where)
    intr = m.intrinsics.camera(f"{where} [intrinsics]") if m.intrinsics is not None else None
    target = tuple(float(x) for x in m.target.pose) if m.target is not None else None
    return TopicMap(**{k: getattr(m, k) for k in _TOPIC_KEYS}, dt=m.dt, intrinsics=intr,
                    marker=Marker.of(m.marker), target_pose=target, where=where,
                    no_camera_info="camera_info_topic" in m.model_fields_set
                    and not m.camera_info_topic)


def load_topic_map(path: str | Path) -> TopicMap:
    """Read and validate a topic map file; every fault is a one-line :class:`ConfigError`."""
    return topic_map_from_dict(read_toml(path), str(path))


@dataclass(frozen=True)
class TopicFlags:
    """The topic-map flags of a command line: ``--topic-map`` (a file) and the topic flags
    that override it; None = not given."""

    topic_map: str | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    twist_topic: str | None = None
    pose_topic: str | None = None
    marker_dict: str | None = None  # --marker-dict
    marker_ids: tuple[int, ...] | None = None  # --marker-id (one id, or four)
    marker_size: float | None = None  # --marker-size [m]

    @property
    def marker(self) -> Marker:
        """The marker the flags give (``""``, ``()``, 0 where not given)."""
        return Marker(self.marker_dict or "", self.marker_ids or (), self.marker_size or 0.0)


def topic_map_from_flags(flags: TopicFlags) -> TopicMap:
    """The map of ``--topic-map`` (if any) with the topic flags applied over it.

    Without ``--topic-map`` and ``--image-topic`` the image topic is ``""``: the bag plant
    then takes the bag's only image topic (and fails listing them when there are several).
    """
    tm = load_topic_map(flags.topic_map) if flags.topic_map else \
        TopicMap(image_topic="", where="command line")
    given = {k: getattr(flags, k) for k in _TOPIC_KEYS if getattr(flags, k) is not None}
    if given.get("image_topic") == "":
        raise ConfigError("--image-topic must not be empty")
    if flags.marker_ids is not None and len(flags.marker_ids) not in (1, 4):
        raise ConfigError(f"--marker-id {','.join(map(str, flags.marker_ids))}: give one id "
                          "(its 4 corners) or four, comma-separated (their centres)")
    if flags.marker_size is not None and not 0 < flags.marker_size <= 100:
        raise ConfigError(f"--marker-size {flags.marker_size:g}: the marker's side in metres, "
                          "in (0, 100]")
    tm = replace(tm, **given) if given else tm
    if flags.camera_info_topic == "":
        tm = replace(tm, no_camera_info=True)
    return replace(tm, marker=flags.marker.over(tm.marker)) if flags.marker != Marker() else tm
