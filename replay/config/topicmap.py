"""Topic maps: which topics of a real robot's bag the replay reads (format 1, TOML).

Example::

    format = 1
    image_topic = "/camera/color/image_raw"        # required: Image or CompressedImage
    camera_info_topic = "/camera/color/camera_info"  # optional, "" = none
    twist_topic = "/cmd_vel"                        # optional: Twist or TwistStamped
    pose_topic = ""                                 # optional: PoseStamped camera pose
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

A map is validated like a scenario: an unknown or missing key or a wrong type is a
:class:`ConfigError` naming the file and the key. The CLI flags ``--image-topic``,
``--camera-info-topic`` and ``--twist-topic`` override the file given by ``--topic-map``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from replay.config.camera import MODELS, CameraModel, camera_model
from replay.config.scenario import FORMAT, _f, _i, _s, dump_toml, read_toml
from replay.errors import ConfigError

_TOPIC_KEYS = ("image_topic", "camera_info_topic", "twist_topic", "pose_topic")
_KEYS = ("format", *_TOPIC_KEYS, "dt", "intrinsics", "marker")
_INTR_KEYS = ("width", "height", "focal_px", "k", "distortion_model", "distortion")
_MARKER_KEYS = ("dictionary", "ids", "size_m")
_FLAGS = {"image_topic": "--image-topic", "camera_info_topic": "--camera-info-topic",
          "twist_topic": "--twist-topic"}


@dataclass(frozen=True)
class Marker:
    """The ArUco/AprilTag target: dictionary (``""`` = the tracker's default), ids (one:
    its corners; four: their centres; none: the lowest id found) and side [m] (0 = unknown)."""

    dictionary: str = ""
    ids: tuple[int, ...] = ()
    size_m: float = 0.0


@dataclass(frozen=True)
class TopicMap:
    """The topics of a bag the replay reads; ``""`` = not mapped. ``dt`` [s], 0 = the
    scenario's ``mpc.dt``. ``where`` names the source (file or flags) for messages."""

    image_topic: str
    camera_info_topic: str = ""
    twist_topic: str = ""
    pose_topic: str = ""
    dt: float = 0.0
    intrinsics: CameraModel | None = None
    marker: Marker = Marker()
    where: str = "topic map"

    def to_dict(self) -> dict[str, Any]:
        """The map as TOML-able data (format 1)."""
        d: dict[str, Any] = {"format": FORMAT}
        d.update({k: getattr(self, k) for k in _TOPIC_KEYS})
        d["dt"] = float(self.dt)
        if self.intrinsics is not None:
            i = self.intrinsics
            d["intrinsics"] = {"width": i.width, "height": i.height, "k": list(i.k),
                               "distortion_model": i.model, "distortion": list(i.dist)}
        if self.marker != Marker():
            m = self.marker
            d["marker"] = {"dictionary": m.dictionary, "ids": list(m.ids), "size_m": m.size_m}
        return d

    def to_toml(self) -> str:
        """The map as a TOML file's text."""
        return dump_toml(self.to_dict())


def topic_map_from_dict(d: Mapping[str, Any], where: str) -> TopicMap:
    """Validate plain data (as parsed from TOML) into a :class:`TopicMap`."""
    if "format" not in d:
        raise ConfigError(f"{where}: missing key 'format' (expected {FORMAT})")
    if d["format"] != FORMAT:
        raise ConfigError(f"{where}: key 'format' = {d['format']!r}, only format {FORMAT} is known")
    for k in d:
        if k not in _KEYS:
            raise ConfigError(f"{where}: unknown key '{k}' (allowed: {', '.join(sorted(_KEYS))})")
    if "image_topic" not in d:
        raise ConfigError(f"{where}: missing key 'image_topic'")
    topics = {k: _s()(where, k, d.get(k, "")) for k in _TOPIC_KEYS}
    if not topics["image_topic"]:
        raise ConfigError(f"{where}: key 'image_topic' must not be empty")
    dt = _f(0.0, 10.0)(where, "dt", d.get("dt", 0.0))
    intr = _intrinsics(d["intrinsics"], where) if "intrinsics" in d else None
    marker = _marker(d["marker"], where) if "marker" in d else Marker()
    return TopicMap(**topics, dt=dt, intrinsics=intr, marker=marker, where=where)


def _table(raw: Any, where: str, name: str, keys: tuple[str, ...]) -> Mapping[str, Any]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: key '{name}' must be a table")
    for k in raw:
        if k not in keys:
            raise ConfigError(f"{where}: unknown key '{name}.{k}' "
                              f"(allowed: {', '.join(sorted(keys))})")
    return raw


def _numbers(where: str, key: str, x: Any, n: tuple[int, ...]) -> list[float]:
    if not isinstance(x, list) or len(x) not in n:
        raise ConfigError(f"{where}: key '{key}' must be a list of {' or '.join(map(str, n))} "
                          "numbers")
    return [_f(-1e9, 1e9)(where, f"{key}[{j}]", v) for j, v in enumerate(x)]


def _intrinsics(raw: Any, where: str) -> CameraModel:
    """``[intrinsics]``: width, height, and K (``k``) or ``focal_px`` (principal point at
    the image centre), optionally a distortion model and its coefficients."""
    t = _table(raw, where, "intrinsics", _INTR_KEYS)
    for key in ("width", "height"):
        if key not in t:
            raise ConfigError(f"{where}: missing key 'intrinsics.{key}'")
    w = _i(16, 8192)(where, "intrinsics.width", t["width"])
    h = _i(16, 8192)(where, "intrinsics.height", t["height"])
    if ("k" in t) == ("focal_px" in t):
        raise ConfigError(f"{where}: give one of 'intrinsics.k' and 'intrinsics.focal_px'")
    if "k" in t:
        k = _numbers(where, "intrinsics.k", t["k"], (9,))
    else:
        f = _f(1.0, 1e5)(where, "intrinsics.focal_px", t["focal_px"])
        k = [f, 0.0, (w - 1) / 2.0, 0.0, f, (h - 1) / 2.0, 0.0, 0.0, 1.0]
    model = _s(*MODELS)(where, "intrinsics.distortion_model", t.get("distortion_model", "none"))
    dist = _numbers(where, "intrinsics.distortion", t.get("distortion", []), tuple(range(15)))
    return camera_model(w, h, k, model, dist, f"{where} [intrinsics]")


def _marker(raw: Any, where: str) -> Marker:
    t = _table(raw, where, "marker", _MARKER_KEYS)
    ids = t.get("ids", [])
    if not isinstance(ids, list) or len(ids) not in (0, 1, 4):
        raise ConfigError(f"{where}: key 'marker.ids' must be a list of 0, 1 or 4 ids")
    return Marker(_s()(where, "marker.dictionary", t.get("dictionary", "")),
                  tuple(_i(0, 1_000_000)(where, f"marker.ids[{j}]", v) for j, v in enumerate(ids)),
                  _f(0.0, 100.0)(where, "marker.size_m", t.get("size_m", 0.0)))


def load_topic_map(path: str | Path) -> TopicMap:
    """Read and validate a topic map file; every fault is a one-line :class:`ConfigError`."""
    return topic_map_from_dict(read_toml(path), str(path))


def topic_map_from_args(args: argparse.Namespace) -> TopicMap:
    """The map of ``--topic-map`` (if any) with the topic flags applied over it.

    Without ``--topic-map`` and ``--image-topic`` the image topic is ``""``: the bag plant
    then takes the bag's only image topic (and fails listing them when there are several).
    """
    path = getattr(args, "topic_map", None)
    tm = load_topic_map(path) if path else TopicMap(image_topic="", where="command line")
    flags: dict[str, Any] = {}
    for key, flag in _FLAGS.items():
        val = getattr(args, key, None)
        if val is None:
            continue
        if not isinstance(val, str):
            raise ConfigError(f"{flag} must be a topic name, got {type(val).__name__}")
        flags[key] = val
    if flags.get("image_topic") == "":
        raise ConfigError("--image-topic must not be empty")
    return replace(tm, **flags) if flags else tm
