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
    focal_px = 600.0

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

from replay.config.scenario import FORMAT, SCHEMA, Camera, _f, _s, dump_toml, read_toml
from replay.errors import ConfigError

_TOPIC_KEYS = ("image_topic", "camera_info_topic", "twist_topic", "pose_topic")
_KEYS = ("format", *_TOPIC_KEYS, "dt", "intrinsics")
_FLAGS = {"image_topic": "--image-topic", "camera_info_topic": "--camera-info-topic",
          "twist_topic": "--twist-topic"}


#: camera intrinsics for a bag without camera info: the scenario's camera record
Intrinsics = Camera


@dataclass(frozen=True)
class TopicMap:
    """The topics of a bag the replay reads; ``""`` = not mapped. ``dt`` [s], 0 = the
    scenario's ``mpc.dt``. ``where`` names the source (file or flags) for messages."""

    image_topic: str
    camera_info_topic: str = ""
    twist_topic: str = ""
    pose_topic: str = ""
    dt: float = 0.0
    intrinsics: Intrinsics | None = None
    where: str = "topic map"

    def to_dict(self) -> dict[str, Any]:
        """The map as TOML-able data (format 1)."""
        d: dict[str, Any] = {"format": FORMAT}
        d.update({k: getattr(self, k) for k in _TOPIC_KEYS})
        d["dt"] = float(self.dt)
        if self.intrinsics is not None:
            i = self.intrinsics
            d["intrinsics"] = {"width": i.width, "height": i.height, "focal_px": i.focal_px}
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
    return TopicMap(**topics, dt=dt, intrinsics=intr, where=where)


def _intrinsics(raw: Any, where: str) -> Intrinsics:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: key 'intrinsics' must be a table")
    fields = SCHEMA["camera"]  # the scenario's own checks for width, height, focal_px
    for k in raw:
        if k not in fields:
            raise ConfigError(f"{where}: unknown key 'intrinsics.{k}' "
                              f"(allowed: {', '.join(sorted(fields))})")
    vals: dict[str, Any] = {}
    for k, check in fields.items():
        if k not in raw:
            raise ConfigError(f"{where}: missing key 'intrinsics.{k}'")
        vals[k] = check(where, f"intrinsics.{k}", raw[k])
    return Intrinsics(**vals)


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
