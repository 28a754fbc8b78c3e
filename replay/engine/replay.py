"""Replay a log: choose the plant, rebuild the stack, run the engine, compare.

Plants (``--plant``): ``log`` (the logged frames; with the recording's configuration the
replay must reproduce it; with another policy it is a *shadow* replay: the camera moves
as recorded, not as the replayed policy would have moved it), ``sim`` (the PyBullet world
rebuilt from the scenario and URDF the log carries, same seed, closed loop: a new log),
``kinematic`` (the fast plant from the same scenario) and ``auto``: ``log`` when the
configuration matches the recording or the log is a real robot's, else ``sim`` when the
log carries a scenario.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from time import perf_counter

import cv2
import numpy as np

from replay.config.scenario import Scenario, scenario_from_text
from replay.config.validate import Overrides
from replay.engine.ahead import TrackAhead
from replay.engine.build import build_engine
from replay.engine.engine import Sink, StageTimes, WriterSink
from replay.engine.plant import Plant
from replay.engine.record import record_run
from replay.engine.reproduce import CommandDiff, Comparison, ReproductionSink
from replay.engine.summary import RunResult
from replay.errors import ConfigError, ForeignLogError, LogError, short_list
from replay.log import LogReader, LogWriter, open_log, schema
from replay.log.provenance import TRACE_CALIBRATION_REPS, run_meta
from replay.log.reader import is_mcap
from replay.plants.logplant import LogPlant
from replay.plants.registry import LOG_PLANTS, PLANTS, PlantOptions, make_plant, plant_choices
from replay.stack.scene import build_scene
from replay.types import JsonDict

IMAGE_TOPICS = ("/camera/image/compressed", "/camera/image")


@dataclass
class ReplayResult:
    """The outcome of one replay: the run's summary, the verdict, what was chosen."""

    log: str
    policy: str
    recorded_policy: str
    plant: str
    result: RunResult
    reproduced: bool | None
    comparison: Comparison | None
    notes: list[str] = field(default_factory=list)
    output: str | None = None
    decoded: int | None = None  # frames that decoded (None: not counted by this plant)
    decode_failures: int = 0  # frames that did not (each a bad_image event with its reason)
    no_verdict: str | None = None  # why ``reproduced`` is None for the recording's config
    command_diff: CommandDiff | None = None  # the commands against the received inputs

    @property
    def final_error(self) -> float | None:
        """The final error [px] when there is one: the true one, else the tracked one."""
        r = self.result
        return _finite(r.final_error_px_truth) if math.isfinite(r.final_error_px_truth) \
            else _finite(r.final_error_px_tracked)

    @property
    def tracked_nothing(self) -> bool:
        """No step had a tracked feature."""
        return self.result.tracked_steps == 0

    def nothing_line(self) -> str:
        """The one line of a replay that tracked nothing, with the first reason."""
        why = self.result.first_loss or "no frame reached the tracker"
        return f"tracked nothing in {self.result.steps} steps: {why}"

    def to_dict(self) -> JsonDict:
        r = self.result
        d: JsonDict = {
            "log": self.log, "policy": self.policy, "recorded_policy": self.recorded_policy,
            "plant": self.plant, "steps": r.steps, "tracked_steps": r.tracked_steps,
            "vta_calls": r.vta_calls, "mpc_solves": r.mpc_solves,
            "final_error_px_truth": _finite(r.final_error_px_truth),
            "final_error_px_tracked": _finite(r.final_error_px_tracked),
            "decoded": self.decoded, "decode_failures": self.decode_failures,
            "first_loss": r.first_loss or None,
            "reproduced": self.reproduced, "no_verdict": self.no_verdict,
            "diverged_at_step": self.comparison.diverged_at_step if self.comparison else None,
            "vta_ms_total": r.vta_ms_total, "mpc_ms_total": r.mpc_ms_total,
            "vta_calls_ahead": r.vta_calls_ahead, "vta_ms_ahead": r.vta_ms_ahead,
            "decode_ms_total": r.decode_ms_total, "reduction": r.reduction,
            "uncertified": r.uncertified, "d_hist": r.to_dict()["d_hist"], "events": dict(r.events),
            "notes": [*self.notes, *r.notes], "output": self.output, **r.metric.to_dict(),
        }
        if self.comparison is not None:
            d["comparison"] = self.comparison.to_dict()
        d["command_diff"] = self.command_diff.to_dict() if self.command_diff else None
        return d


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class ReplayRequest:
    """What ``stibvs-replay`` asks of any input format: the "what if" scenario overrides,
    the plant, the trace output, the number of steps, and for a real robot's bag the
    scenario and the topics (see :mod:`replay.config.topicmap`)."""

    overrides: Overrides = field(default_factory=dict)
    plant: str = "auto"
    output: str | None = None
    force: bool = False
    steps: int | None = None
    scenario: str | None = None
    topic_map: str | None = None
    image_topic: str | None = None
    camera_info_topic: str | None = None
    twist_topic: str | None = None
    pose_topic: str | None = None
    desired_from_frame: int | None = None  # a bag: s* from the tracker on frame K
    desired_from_time: float | None = None  # a bag: s* from the frame at T [s]


@dataclass(frozen=True)
class StibvsInput:
    """One of our logs, opened (scanned) once."""

    reader: LogReader

    @property
    def steps(self) -> int | None:
        return self.reader.steps or None

    def cannot_reproduce(self, request: ReplayRequest) -> str | None:
        return cannot_reproduce(self.reader, request.overrides, request.plant)

    def replay(self, request: ReplayRequest, sinks: Sequence[Sink] = ()) -> ReplayResult:
        if request.desired_from_frame is not None or request.desired_from_time is not None:
            raise ConfigError(f"{self.reader.path}: --desired-from-frame/--desired-from-time "
                              "are for real robot bags; our logs carry s* in their scenario")
        return replay_log(self.reader.path, request.overrides, request.plant, request.output,
                          request.force, tuple(sinks), request.steps, self.reader)


def open_stibvs(path: Path) -> StibvsInput | None:
    """The ``stibvs`` reader: an MCAP file (by its magic, or a ``.mcap`` that is empty or
    cut) with a scenario in its metadata. Another tool's MCAP (another profile, or no
    scenario) is not ours (None); one of ours that does not read is a :class:`LogError`."""
    if not path.is_file() or (path.suffix != ".mcap" and not is_mcap(path)):
        return None
    try:
        reader = open_log(path)  # checks everything: the one-line error of a broken log
    except ForeignLogError:
        return None
    return StibvsInput(reader) if "scenario_toml" in reader.meta else None


def logged_scenario(reader: LogReader) -> Scenario:
    """The scenario a log carries (validated like a file)."""
    text = reader.scenario_text
    if not text:
        raise ConfigError(f"{reader.path}: the log carries no scenario; pass --scenario")
    return scenario_from_text(text, f"{reader.path} (embedded scenario)")


def same_configuration(reader: LogReader, sc: Scenario) -> bool:
    """Whether ``sc``'s controller part is the recording's (the hash the log carries)."""
    rec_hash = reader.meta.get("controller_hash", logged_scenario(reader).controller_hash())
    return sc.controller_hash() == rec_hash


#: the topics of the recorded decisions a reproduction compares with
DECISION_TOPICS = (schema.T_FEATURES, schema.T_PLAN, schema.T_TRIGGER)


def nothing_recorded(reader: LogReader) -> str | None:
    """Why the log has no recorded decisions to compare a replay with (one line: the
    decision topics that are missing or empty), or None when it has them all."""
    missing = [t for t in DECISION_TOPICS if reader.topics.get(t, ("", 0))[1] == 0]
    if not missing:
        return None
    return (f"nothing recorded to compare with: the log has no {', '.join(missing)} "
            "messages (stripped?)")


def cannot_reproduce(reader: LogReader | None, overrides: Overrides,
                     plant: str) -> str | None:
    """Why a replay of this log with these overrides and ``--plant`` has no reproduction
    verdict (one line), or None when it has one. ``reader`` None: a real robot's bag."""
    if reader is None:
        return "a real robot's bag carries no recorded decisions to reproduce"
    if plant not in LOG_PLANTS:
        return f"--plant {plant} runs a new closed loop; only the log plant can reproduce"
    stripped = nothing_recorded(reader)
    if stripped is not None:
        return stripped
    recorded = logged_scenario(reader)
    sc = recorded.replace(**overrides) if overrides else recorded
    if same_configuration(reader, sc):
        return None
    rec = {sec: t for sec, t in recorded.to_dict().items() if isinstance(t, dict)}
    changed = [f"{sec}.{k} = {v!r} (recorded {rec.get(sec, {}).get(k)!r})"
               for sec, kv in overrides.items() for k, v in kv.items()
               if rec.get(sec, {}).get(k) != v]
    if changed:
        return f"the flags change the recorded configuration: {', '.join(changed)}"
    return "the log's controller hash is not its own scenario's (recorded by other code?)"


def choose_plant(requested: str, same_config: bool, real_robot: bool, has_scenario: bool) -> str:
    """The ``auto`` rule of the module docstring."""
    if requested != "auto":
        return requested
    if same_config or real_robot:
        return "log"
    return "sim" if has_scenario else "log"


def reference_image(reader: LogReader) -> np.ndarray | None:
    """The ORB reference image a recording carries (decoded from its attachment bytes)."""
    data = reader.attachments.get("reference.png")
    if not data:
        return None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    return None if img is None else np.asarray(img, dtype=np.uint8)


def replay_log(
    path: str | Path,
    overrides: Overrides,
    plant: str = "auto",
    output: str | Path | None = None,
    force: bool = False,
    sinks: tuple[Sink, ...] = (),
    steps: int | None = None,
    reader: LogReader | None = None,
    times: StageTimes | None = None,
) -> ReplayResult:
    """Replay one of our logs (see the module docstring); ``reader``: the log already
    opened by the caller (opening scans the whole file once); ``times``: filled with the
    wall time of each stage (``setup``: from the call to the first step, opening the log
    included; ``finish``: closing the trace)."""
    t_start = perf_counter()
    if plant not in LOG_PLANTS and plant not in PLANTS:
        raise ConfigError(f"--plant {plant!r} is not installed (known: "
                          f"{', '.join(plant_choices())})")
    reader = reader or open_log(path)
    reader.require_steps()
    if plant in ("auto", "log") and not any(t in reader.topics for t in IMAGE_TOPICS):
        have = short_list(sorted(reader.topics)) or "none"
        trace = " (a replay trace?)" if reader.meta.get("kind") == "replay-trace" else ""
        raise LogError(f"{path}: no camera frames ({' or '.join(IMAGE_TOPICS)}) to replay"
                       f"{trace}; the log has: {have}")
    recorded = logged_scenario(reader)
    sc = recorded.replace(**overrides) if overrides else recorded
    same = same_configuration(reader, sc)
    chosen = choose_plant(plant, same, False, True)
    n = steps or sc.run.steps
    notes = []
    if plant == "auto":
        why = ("the configuration matches the recording's" if same else
               "the configuration differs from the recording's and the log carries its "
               "scenario")
        notes.append(f"--plant auto picked '{chosen}': {why}")
    notes += reader.notes
    base = ReplayResult(str(path), sc.trigger.policy, recorded.trigger.policy, chosen,
                        RunResult(), None, None, notes)
    engine_plant: Plant
    cmp_sink: ReproductionSink | None = None
    if chosen != "kinematic" and chosen not in LOG_PLANTS:
        return _replay_sim(base, sc.replace(run={"steps": n}), reader, chosen, output, force,
                           sinks)
    engine = build_engine(sc, build_scene(sc), reference_image=reference_image(reader))
    if chosen == "kinematic":
        engine_plant = make_plant("kinematic", sc)
        notes.append("kinematic plant: the fast model of the scenario, not the logged run")
    else:
        work = (TrackAhead(engine.tracker, sc.target.initial_features)
                if engine.tracker.image_only else None)
        lp = LogPlant(reader, work=work)
        engine_plant = lp
        base.no_verdict = nothing_recorded(reader) if same else None
        cmp_sink = ReproductionSink(lp, strict=same and base.no_verdict is None)
        if not same:
            notes.append(
                f"shadow (open-loop) replay: policy {sc.trigger.policy} sees the frames of a "
                f"{recorded.trigger.policy} run; the camera moved as recorded, so its counts "
                "and errors are not what this policy would do in closed loop (use --plant sim)")
    all_sinks: list[Sink] = list(sinks)
    if cmp_sink is not None:
        all_sinks.append(cmp_sink)
    writer: LogWriter | None = None
    if output:
        writer = trace_writer(output, force, sc, str(reader.path), chosen)
        all_sinks.append(WriterSink(writer, frames=False))
    t_run = perf_counter()
    try:
        base.result = engine.run(engine_plant, n, sinks=all_sinks, times=times)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        engine_plant.close()
    t_fin = perf_counter()
    if writer is not None:
        base.output = str(writer.finish())
    if times is not None:
        times.setup += (t_run - t_start) * 1e3
        times.finish += (perf_counter() - t_fin) * 1e3
    if isinstance(engine_plant, LogPlant):
        base.decoded = engine_plant.frames_decoded
        base.decode_failures = engine_plant.decode_failures
    if cmp_sink is not None:  # the log plant's received inputs are the recorded commands
        base.command_diff = CommandDiff(cmp_sink.cmp.command_diffs)
    if cmp_sink is not None and same and base.no_verdict:
        base.comparison = cmp_sink.cmp
        notes.append(f"no reproduction verdict: {base.no_verdict}")
    elif cmp_sink is not None and same:
        base.comparison = cmp_sink.cmp
        base.reproduced = cmp_sink.cmp.reproduced
        if cmp_sink.cmp.tie_at_step is not None:
            notes.append(f"tie at step {cmp_sink.cmp.tie_at_step}: a trigger margin within "
                         f"tie_eps of zero; compared up to there")
    elif cmp_sink is not None:
        base.comparison = cmp_sink.cmp
    return base


def trace_writer(output: str | Path, force: bool, sc: Scenario, source: str, plant: str,
                 extra: dict[str, str] | None = None) -> LogWriter:
    """The writer of a replay trace: a frameless stibvs log of the replayed steps."""
    meta = run_meta(sc, {"plant": plant, "trace_of": source, "kind": "replay-trace",
                         **(extra or {})}, calibration_reps=TRACE_CALIBRATION_REPS)
    return LogWriter(output, meta=meta, attachments={}, image_format="none", force=force)


def _replay_sim(base: ReplayResult, sc: Scenario, reader: LogReader, plant: str,
                output: str | Path | None, force: bool, sinks: tuple[Sink, ...]) -> ReplayResult:
    """A closed-loop counterfactual on a registered plant (``sim``: the PyBullet world
    rebuilt from the log's scenario and the URDF it carries)."""
    urdf = reader.attachments.get("youbot.urdf")
    opts = PlantOptions(urdf=urdf.decode("utf-8") if urdf else None)
    engine_plant = make_plant(plant, sc, opts)
    path = str(reader.path)
    out = Path(output) if output else Path(path.removesuffix(".mcap") +
                                           f".{sc.trigger.policy.replace(':', '')}.{plant}.mcap")
    rr = record_run(sc, out, engine_plant, force=force, sinks=sinks)
    base.result = rr.result
    base.output = str(rr.path)
    what = "the URDF the log carries" if urdf else "the packaged URDF (the log carries none)"
    base.notes.append(f"closed-loop counterfactual: the {plant} plant rebuilt from the log's "
                      f"scenario (seed {sc.run.seed}) and {what}, driven by "
                      f"{sc.trigger.policy}; new log {rr.path}")
    return base
