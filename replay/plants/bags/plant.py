"""The bag plant: a real robot's bag played step by step.

Step k is at ``t_k = t0 + k dt`` with ``t0`` the stamp of the first frame (header stamp,
else the bag timestamp); it sees the latest frame stamped at or before ``t_k`` if that
frame is at most ``dt/2`` old, else no image and a ``missing_frame`` event (the tracker
then reports a bad image: a tracker loss, never a crash). Frames are decoded only at
trigger instants, timed as ``decode_ms``. The robot moved as recorded: the plant applies
nothing, and reports the achieved twist and the received input when the topic map names
a pose and a twist topic (:mod:`replay.plants.bags.truth`).
"""

from __future__ import annotations

import contextlib
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from replay.config.camera import CameraModel
from replay.config.topicmap import TopicMap
from replay.engine.plant import Plant
from replay.errors import LogError
from replay.log.rosmsg import Frame, PoseStamped, Twist, TwistStamped
from replay.plants.bags.reader import (
    Latest,
    Stream,
    bag_path,
    decode_frame,
    find_topic,
    frame_text,
    open_reader,
)
from replay.plants.bags.truth import TruthModel, achieved, pose_of, received_at, twist_of
from replay.types import F64, Applied, Event, EventKind, JsonDict, Observation

T = TypeVar("T")


@dataclass(frozen=True)
class BagFacts:
    """What the plant found out about the bag (for notes and ``info``)."""

    image_topic: str
    frames: int  # messages on the image topic
    camera: CameraModel  # the frames' camera (the bag's, or the scenario's when it has none)



class BagPlant(Plant):
    """Plays a real robot's bag step by step (see the module docstring). ``camera``: the
    frames' camera; a frame of another size is one ``frame_size`` event per run (naming
    both sizes and the fix) and then a tracker loss on its step. ``truth``: how the pose
    topic gives ground truth (:mod:`replay.plants.bags.truth`), None without one."""

    name = "bag"

    def __init__(self, path: str | Path, tm: TopicMap, dt: float, camera: CameraModel,
                 image_topic_name: str, truth: TruthModel | None = None) -> None:
        self.path = bag_path(path)
        self.tm = tm
        self.truth = truth
        self.dt_ns = round(dt * 1e9)
        self._pose_cache: dict[int, tuple[int, F64] | None] = {}
        self._pose_events: list[Event] = []
        self.received_steps = 0
        self.pose_steps = 0
        self._streams: list[Stream[object]] = []
        self.frames_decoded = 0
        self.decode_failures: Counter[str] = Counter()
        self._size_reported = False
        try:
            self._open(camera, image_topic_name)
        except BaseException:
            self.close()
            raise

    def _open(self, camera: CameraModel, topic: str) -> None:
        self._images = Latest(self._stream(Stream[Frame](self.path, "image_topic", topic)))
        if self._images.pending is None:
            raise LogError(f"{self.path}: topic {topic} has no messages")
        self.t0 = self._images.pending[0]
        self.facts = BagFacts(topic, self._images.stream.count, camera)
        for role in ("twist_topic", "pose_topic"):
            if getattr(self.tm, role):
                with contextlib.closing(open_reader(self.path)) as probe:
                    find_topic(probe, self.path, role, getattr(self.tm, role))
        tw, pose = self.tm.twist_topic, self.tm.pose_topic
        self._twists = Latest(self._stream(
            Stream[TwistStamped | Twist](self.path, "twist_topic", tw))) if tw else None
        self._poses = Latest(self._stream(
            Stream[PoseStamped](self.path, "pose_topic", pose))) if pose else None

    def _stream(self, st: Stream[T]) -> Stream[T]:
        self._streams.append(st)
        return st

    def t_of(self, k: int) -> int:
        """The bag time of step k [ns] (on the frames' clock)."""
        return self.t0 + k * self.dt_ns

    def observe(self, k: int, need_image: bool) -> Observation:
        t = self.t_of(k)
        events = self._images.advance(t, k)
        pose = self._pose(k)
        events += self._pose_events
        self._pose_events = []
        truth = self.truth.truth(pose[1]) if self.truth is not None and pose else None
        cur = self._images.current
        fresh = cur is not None and 2 * (t - cur[0]) <= self.dt_ns
        if not fresh and self._images.exhausted:
            return Observation(k=-1, t_ns=0)  # the bag has no more frames
        if not fresh:
            age = "none yet" if cur is None else f"latest {(t - cur[0]) / 1e6:.1f} ms old"
            events.append(Event(EventKind.MISSING_FRAME,
                                f"step {k}: no {self.facts.image_topic} frame within "
                                f"dt/2 before {t} ns ({age})"))
        image, decode_ms = None, 0.0
        if fresh and need_image and cur is not None:
            t_start = time.perf_counter()
            image, why = decode_frame(cur[1])
            decode_ms = (time.perf_counter() - t_start) * 1e3
            if image is None:
                self.decode_failures[why] += 1
                events.append(Event(EventKind.BAD_IMAGE,
                                    f"step {k}: the {frame_text(cur[1])} frame stamped "
                                    f"{cur[0]} ns does not decode: {why}"))
            else:
                self.frames_decoded += 1
                events += self._size_event(k, image)
        return Observation(k=k, t_ns=k * self.dt_ns, image=image, truth=truth,
                           decode_ms=decode_ms, events=tuple(events))

    def _size_event(self, k: int, image: NDArray[np.uint8]) -> list[Event]:
        """The ``frame_size`` event, the first time a frame's size is not the camera's."""
        cam = self.facts.camera
        h, w = image.shape[:2]
        if (w, h) == (cam.width, cam.height) or self._size_reported:
            return []
        self._size_reported = True
        return [Event(EventKind.FRAME_SIZE,
                      f"step {k}: {self.path}: the {self.facts.image_topic} frames are "
                      f"{w}x{h} px, the camera ({cam.source}) is {cam.width}x{cam.height} px; "
                      f"pass --camera-info-topic with this camera's info or an [intrinsics] "
                      f"table in --topic-map (reported once; every such frame is a tracker "
                      f"loss)")]

    def apply(self, k: int, v: F64) -> Applied:
        """The robot moved as recorded: the achieved twist from the camera poses of steps k
        and k+1 (:func:`replay.plants.bags.truth.achieved`), when the pose topic has both."""
        if self._poses is None:
            return Applied()
        return Applied(achieved=achieved(self._pose(k), self._pose(k + 1)))

    def recorded_command(self, k: int) -> F64 | None:
        """The twist the robot received during step k [m/s, rad/s] (the rule of
        :mod:`replay.plants.bags.truth`), None without a twist topic or a recent message."""
        if self._twists is None:
            return None
        t = self.t_of(k)
        self._twists.advance(t + self.dt_ns // 2, k)
        cur = self._twists.current
        if cur is None or not received_at(cur[0], t, self.dt_ns):
            return None
        self.received_steps += 1
        return twist_of(cur[1])

    def _pose(self, k: int) -> tuple[int, F64] | None:
        """(stamp [ns], T_wc) of step k: the latest pose at or before t_k, at most dt/2 old
        (steps asked in order; out-of-order messages become events of the next observe)."""
        if k in self._pose_cache or self._poses is None:
            return self._pose_cache.get(k)
        t = self.t_of(k)
        self._pose_events += self._poses.advance(t, k)
        cur = self._poses.current
        got = (cur[0], pose_of(cur[1])) if cur is not None and 2 * (t - cur[0]) <= self.dt_ns \
            else None
        self.pose_steps += got is not None
        self._pose_cache = {j: v for j, v in self._pose_cache.items() if j >= k - 1}
        self._pose_cache[k] = got
        return got

    def info(self) -> JsonDict:
        return {"plant": self.name, "bag": str(self.path), "image_topic": self.facts.image_topic,
                "frames": self.facts.frames, "frames_decoded": self.frames_decoded,
                "decode_failures": sum(self.decode_failures.values()), "t0_ns": self.t0,
                "camera": self.facts.camera.describe(), "twist_topic": self.tm.twist_topic,
                "pose_topic": self.tm.pose_topic,
                "truth_source": self.truth.describe() if self.truth is not None else ""}

    def close(self) -> None:
        for st in self._streams:
            st.close()
        self._streams.clear()
