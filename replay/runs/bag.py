"""Replaying a real robot's bag: the bag plant under the engine, and the ``ros2`` and
``ros1`` input formats of ``stibvs-replay``.

A bag holds no ground truth of its own and the robot's motion is what was recorded, so a
bag replay is always a shadow (open-loop) replay: :func:`replay_bag` reports plant
``log``, recorded policy ``unknown (real robot)`` and no reproduction verdict.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from replay.config.scenario import Scenario
from replay.config.validate import Overrides
from replay.engine.build import build_engine, build_tracker
from replay.engine.engine import Sink, WriterSink
from replay.engine.summary import RunResult
from replay.errors import ConfigError
from replay.log import LogWriter
from replay.plants.bags.options import BagOptions, GoalOptions
from replay.plants.bags.plant import BagPlant
from replay.plants.bags.reader import file_head
from replay.plants.bags.setup import bag_truth, setup_bag
from replay.runs.cpus import CpuChoice
from replay.runs.log import cannot_reproduce, trace_writer
from replay.runs.reproduce import CommandDiff
from replay.runs.result import ReplayRequest, ReplayResult
from replay.stack.scene import build_scene


def replay_bag(
    path: str | Path,
    opts: BagOptions,
    overrides: Overrides,
    sinks: tuple[Sink, ...] = (),
) -> ReplayResult:
    """Shadow-replay a real robot's bag (see the module docstring)."""
    if opts.plant not in ("auto", "log"):
        raise ConfigError(f"--plant {opts.plant} needs one of our logs; a real robot's bag "
                          "replays on its recorded frames (--plant log)")
    st = setup_bag(path, opts, overrides)
    sc = st.scenario
    truth = bag_truth(st) if st.topic_map.pose_topic else None
    plant = BagPlant(st.path, st.topic_map, sc.mpc.dt, st.camera, st.topic, truth)
    diff = CommandDiff()
    try:
        tracker = build_tracker(sc, st.reference, camera=st.camera)
        engine = build_engine(sc, build_scene(sc), tracker=tracker)
        writer = _trace_writer(opts, sc, plant, st.reference)
        all_sinks = (*sinks, diff,
                     *([WriterSink(writer, frames=False)] if writer is not None else []))
        try:
            result = engine.run(plant, opts.steps or sys.maxsize, sinks=all_sinks)
        except BaseException:
            if writer is not None:
                writer.abort()
            raise
        output = str(writer.finish()) if writer is not None else None
    finally:
        plant.close()
    notes = st.notes + _notes(sc, plant, result, diff)
    return ReplayResult(str(path), sc.trigger.policy, "unknown (real robot)", "log", result,
                        None, None, notes, output, decoded=plant.frames_decoded,
                        decode_failures=sum(plant.decode_failures.values()),
                        command_diff=diff if st.topic_map.twist_topic else None,
                        cpus=CpuChoice(1, "a bag is read inline"))


def _notes(sc: Scenario, plant: BagPlant, result: RunResult, diff: CommandDiff) -> list[str]:
    f = plant.facts
    failed = sum(plant.decode_failures.values())
    why = f", {failed} did not decode: {plant.decode_failures.most_common(1)[0][0]}" \
        if failed else ""
    truth = (f"ground truth from the {plant.truth.describe()} ({plant.pose_steps} steps with "
             "a pose)") if plant.truth is not None else \
        "no ground truth (errors are from the tracked features)"
    notes = [
        f"shadow replay of a real robot's bag: the camera moved as recorded, so policy "
        f"{sc.trigger.policy}'s trigger counts, d and errors are what it computes on those "
        f"frames, not what it would do in closed loop; {truth}; no reproduction verdict",
        f"frames from {f.image_topic} ({f.frames} messages, {plant.frames_decoded} decoded"
        f"{why}), one step every {sc.mpc.dt:g} s from the first frame",
    ]
    if plant.tm.twist_topic:
        notes.append(f"received input from {plant.tm.twist_topic}: {diff.describe()}")
    if sc.mpc.joint_rate_rows or sc.mpc.actuation == "plant":
        notes.append("a bag has no kinematic model of the robot: the OCP keeps the box (6) "
                     "without joint-rate rows and plans with the commanded twist "
                     "(mpc.joint_rate_limits and mpc.actuation = 'plant' need one)")
    return notes


def _trace_writer(opts: BagOptions, sc: Scenario, plant: BagPlant,
                  reference: np.ndarray | None) -> LogWriter | None:
    """The replay trace writer of ``-o/--output`` (a frameless stibvs log, with the ORB
    reference image when there is one), or None."""
    if not opts.output:
        return None
    info = {k: str(v) for k, v in plant.info().items() if k != "plant"}
    return trace_writer(opts.output, opts.force, sc, str(plant.path), "log", info, reference)


@dataclass(frozen=True)
class BagInput:
    """A ROS 1 or ROS 2 bag (opened by rosbags when it is replayed)."""

    path: Path

    @property
    def steps(self) -> int | None:
        return None

    def cannot_reproduce(self, request: ReplayRequest) -> str | None:
        return cannot_reproduce(None, request.overrides, request.plant)

    def replay(self, request: ReplayRequest, sinks: Sequence[Sink] = ()) -> ReplayResult:
        return replay_bag(self.path, bag_options(request), request.overrides, tuple(sinks))


def bag_options(request: ReplayRequest) -> BagOptions:
    """The options of a bag replay from what ``stibvs-replay`` asks."""
    r = request
    return BagOptions(scenario=r.scenario, topics=r.topics,
                      goal=GoalOptions(r.desired_from_frame, r.desired_from_time),
                      steps=r.steps, output=r.output, force=r.force, plant=r.plant)


def open_ros2(path: Path) -> BagInput | None:
    """The ``ros2`` reader: a bag folder (``metadata.yaml``, ``*.db3`` or ``*.mcap``
    inside), a ``.db3`` or ``metadata.yaml``, or an MCAP file (the ``stibvs`` reader, first
    in the registry, has taken ours)."""
    if path.is_dir():
        inside = (path / "metadata.yaml").exists() or any(path.glob("*.db3")) or any(
            path.glob("*.mcap"))
        return BagInput(path) if inside else None
    if path.suffix == ".db3" or path.name == "metadata.yaml" or file_head(path).startswith(
            b"\x89MCAP"):
        return BagInput(path)
    return None


def open_ros1(path: Path) -> BagInput | None:
    """The ``ros1`` reader: a ``.bag`` file or a file with the ``#ROSBAG`` magic."""
    if path.is_file() and (path.suffix == ".bag" or file_head(path).startswith(b"#ROSBAG")):
        return BagInput(path)
    return None
