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

A map is validated like a scenario (:mod:`replay.config.validate`): an unknown or missing
key, a wrong type or an out-of-range value is a :class:`ConfigError` naming the file and
the key. The CLI flags ``--image-topic``,
``--camera-info-topic`` and ``--twist-topic`` override the file given by ``--topic-map``
(:class:`TopicFlags`, :func:`resolve_topic_map`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pydantic import Field

from replay.config.scenario import Camera, dump_toml
from replay.config.validate import FORMAT, Table, load_model, model_from_dict
from replay.errors import ConfigError

_TOPIC_KEYS = ("image_topic", "camera_info_topic", "twist_topic", "pose_topic")
_FLAGS = {"image_topic": "--image-topic", "camera_info_topic": "--camera-info-topic",
          "twist_topic": "--twist-topic"}


#: camera intrinsics for a bag without camera info: the scenario's camera table
Intrinsics = Camera


class TopicMapFile(Table):
    """A topic map file (format 1) as written; :class:`TopicMap` is the record."""

    image_topic: str = Field(min_length=1)
    camera_info_topic: str = ""
    twist_topic: str = ""
    pose_topic: str = ""
    dt: float = Field(default=0.0, ge=0.0, le=10.0)  # [s]
    intrinsics: Intrinsics | None = None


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
            d["intrinsics"] = self.intrinsics.model_dump()
        return d

    def to_toml(self) -> str:
        """The map as a TOML file's text."""
        return dump_toml(self.to_dict())


def _record(m: TopicMapFile, where: str) -> TopicMap:
    return TopicMap(**{k: getattr(m, k) for k in _TOPIC_KEYS}, dt=m.dt,
                    intrinsics=m.intrinsics, where=where)


def topic_map_from_dict(d: Any, where: str) -> TopicMap:
    """Validate plain data (as parsed from TOML) into a :class:`TopicMap`."""
    return _record(model_from_dict(d, TopicMapFile, where), where)


def load_topic_map(path: str | Path) -> TopicMap:
    """Read and validate a topic map file; every fault is a one-line :class:`ConfigError`."""
    return _record(load_model(path, TopicMapFile), str(path))


@dataclass(frozen=True)
class TopicFlags:
    """Where the topics of a bag come from: a topic map file (``--topic-map``) and the
    topic flags over it (``--image-topic``, ``--camera-info-topic``, ``--twist-topic``);
    ``None`` = not given."""

    topic_map: str | Path | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    twist_topic: str | None = None


def resolve_topic_map(flags: TopicFlags) -> TopicMap:
    """The map of ``flags.topic_map`` (if any) with the topic flags applied over it.

    Without a map file and an image topic the image topic is ``""``: the bag plant then
    takes the bag's only image topic (and fails listing them when there are several).
    """
    path = flags.topic_map
    tm = load_topic_map(path) if path else TopicMap(image_topic="", where="command line")
    over = {k: getattr(flags, k) for k in _FLAGS if getattr(flags, k) is not None}
    if over.get("image_topic") == "":
        raise ConfigError(f"{_FLAGS['image_topic']} must not be empty")
    return replace(tm, **over) if over else tm
