"""What a bag replay is built from: the image topic, the bag's camera, the scenario
mapped to that camera (:func:`replay.stack.camera.for_camera`), the goal from a frame
(:mod:`replay.plants.bags.goal`) and the ground truth of a pose topic
(:mod:`replay.plants.bags.truth`). ``stibvs-replay BAG`` and ``stibvs-scenario from-bag``
both start here.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from replay.config.camera import CameraModel, pinhole
from replay.config.scenario import Scenario, load_scenario
from replay.config.topicmap import Marker, TopicMap, topic_map_from_flags
from replay.config.validate import Overrides
from replay.errors import ConfigError
from replay.facts import learn
from replay.log.rosmsg import PoseStamped
from replay.plants.bags.goal import apply_goal
from replay.plants.bags.options import BagOptions
from replay.plants.bags.reader import (
    Latest,
    Stream,
    bag_path,
    check_info_size,
    check_scenario_size,
    find_camera,
    find_topic,
    image_topic,
    info_topics,
    open_reader,
)
from replay.plants.bags.truth import GoalFrame, TruthModel, pose_of, truth_model
from replay.stack.camera import for_camera
from replay.types import F64

#: the scenario of a bag replayed without ``--scenario`` (package data of replay.config)
TEMPLATE = "scenario_template.toml"


def template_scenario() -> Scenario:
    """The scenario of a bag replayed without ``--scenario`` (the template file)."""
    with resources.as_file(resources.files("replay.config") / TEMPLATE) as path:
        return load_scenario(path)


def _scenario(opts: BagOptions, overrides: Overrides,
              tm: TopicMap) -> tuple[Scenario, list[str]]:
    """The scenario for a bag: ``--scenario`` (else the template, when the goal comes from
    the bag), the overrides, and the map's ``dt`` [s]."""
    if not opts.scenario and not opts.goal.requested:
        raise ConfigError("a real robot's bag needs --scenario, or --desired-from-frame / "
                          "--desired-from-time to take s* from the bag")
    sc = load_scenario(opts.scenario) if opts.scenario else template_scenario()
    notes = [] if opts.scenario else [f"no --scenario: the controller of {TEMPLATE}"]
    sc = sc.replace(**overrides) if overrides else sc
    if tm.dt > 0 and tm.dt != sc.mpc.dt:
        notes.append(f"step length dt = {tm.dt:g} s from {tm.where} (the scenario has "
                     f"{sc.mpc.dt:g} s): the MPC predicts with the bag's dt")
        sc = sc.replace(mpc={"dt": tm.dt})
    return sc, notes


@dataclass(frozen=True)
class BagSetup:
    """Everything a bag replay is built from (also what ``stibvs-scenario from-bag`` writes).
    ``goal``: the goal frame's stamp [ns] and the marker's pose in the camera there (PnP),
    when the goal came from a frame and the marker's size is known."""

    path: Path
    topic: str
    scenario: Scenario
    camera: CameraModel
    marker: Marker
    notes: list[str]
    reference: np.ndarray | None = None  # the orb tracker's reference image (goal frame)
    topic_map: TopicMap = field(default_factory=lambda: TopicMap(image_topic=""))
    goal: GoalFrame | None = None


def setup_bag(path: str | Path, opts: BagOptions,
              overrides: Overrides) -> BagSetup:
    """The image topic, the camera, the scenario mapped to it and the goal (see
    :mod:`replay.plants.bags.goal`) for a bag replay."""
    p = bag_path(path)
    tm = topic_map_from_flags(opts.topics)
    with contextlib.closing(open_reader(p)) as probe:
        learn(topics={c.topic: c.msgtype for c in probe.connections})
        topic = image_topic(probe, p, tm)
        learn(image_topic=topic, frames=sum(c.msgcount for c in probe.connections
                                            if c.topic == topic))
        find_topic(probe, p, "image_topic", topic)
        for role in ("camera_info_topic", "twist_topic", "pose_topic"):
            if getattr(tm, role):
                find_topic(probe, p, role, getattr(tm, role))
        camera = find_camera(probe, p, tm, topic)
    if camera is not None and camera.source.startswith("camera info on "):
        check_info_size(p, topic, camera)
    sc, notes = _scenario(opts, overrides, tm)
    learn(tracker=sc.run.tracker)
    if sc.run.tracker == "ideal":
        raise ConfigError(f"{p}: --tracker ideal needs a plant that measures the features "
                          "(sim, kinematic); a bag has frames only: use blobs, orb, aruco or "
                          "apriltag")
    if camera is None:
        why = ("--camera-info-topic '' (the scenario's camera)" if tm.no_camera_info else
               f"no camera_info found ({', '.join(info_topics(topic))} looked for) and no "
               "[intrinsics]")
        check_scenario_size(p, topic, sc.camera.width, sc.camera.height, why)
        camera = pinhole(sc.camera.width, sc.camera.height, sc.camera.focal_px,
                         f"scenario '{sc.name}'")
        notes.append(f"{why}: the scenario's camera {sc.camera.width}x{sc.camera.height} px, "
                     f"focal {sc.camera.focal_px:g} px is assumed")
    else:
        try:
            sc, rule = for_camera(sc, camera)
        except ConfigError as err:  # a camera info of absurd figures
            raise ConfigError(f"{p}: the camera of {camera.source} ({camera.width}x"
                              f"{camera.height} px, fx {camera.fx:g}, fy {camera.fy:g} px) "
                              f"gives no valid scenario: {err}") from err
        notes.append(rule)
    marker = tm.marker.over(Marker.of(sc.marker))
    reference, frame = None, None
    if opts.goal.requested:
        goal = apply_goal(p, topic, sc, camera, marker, opts.goal)
        sc, marker, reference, frame = goal.scenario, goal.marker, goal.reference, goal.frame
        notes += goal.notes
    elif sc.run.tracker == "orb":
        raise ConfigError(f"{p}: --tracker orb on a bag takes its reference image from the "
                          "goal frame: give --desired-from-frame K or --desired-from-time T")
    if marker != Marker.of(sc.marker):
        sc = sc.replace(marker=marker.to_dict())
    return BagSetup(p, topic, sc, camera, marker, notes, reference, tm, frame)


def bag_truth(st: BagSetup) -> TruthModel:
    """The truth model of a bag with a pose topic (:func:`replay.plants.bags.truth.truth_model`;
    a PnP target is placed by the camera pose at the goal frame's stamp)."""
    goal_pose = None
    if st.goal is not None and st.goal.t_cm is not None and st.topic_map.target_pose is None:
        goal_pose = pose_near(st.path, st.topic_map.pose_topic, st.goal.stamp_ns,
                              round(st.scenario.mpc.dt * 1e9))
    return truth_model(st.topic_map, st.marker, st.scenario.camera.focal_px, st.goal, goal_pose)


def pose_near(path: Path, topic: str, t_ns: int, dt_ns: int) -> F64 | None:
    """The camera pose (4x4) of the latest message on ``topic`` stamped at or before
    ``t_ns``, if at most ``dt/2`` old [ns]; None otherwise."""
    st = Stream[PoseStamped](path, "pose_topic", topic)
    try:
        latest = Latest(st)
        latest.advance(t_ns, -1)
        cur = latest.current
    finally:
        st.close()
    return pose_of(cur[1]) if cur is not None and 2 * (t_ns - cur[0]) <= dt_ns else None
