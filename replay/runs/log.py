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

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from time import perf_counter

import cv2
import numpy as np

from replay.config.scenario import Scenario
from replay.config.validate import Overrides
from replay.engine.build import build_engine
from replay.engine.engine import Engine, Sink, StageTimes, WriterSink
from replay.engine.plant import Plant
from replay.engine.summary import RunResult
from replay.engine.track_ahead import TrackRecordedTriggers
from replay.errors import ConfigError, ForeignLogError, LogError, short_list
from replay.facts import learn
from replay.log import LogReader, LogWriter, open_log, schema
from replay.log.provenance import TRACE_CALIBRATION_REPS, logged_scenario, run_meta
from replay.log.reader import is_mcap
from replay.plants.logplant import LogPlant
from replay.plants.registry import LOG_PLANTS, PLANTS, PlantOptions, make_plant, plant_choices
from replay.runs.cpus import CpuChoice, choose_cpus, this_machine
from replay.runs.record import record_run
from replay.runs.reproduce import CommandDiff, ReproductionSink
from replay.runs.result import ReplayRequest, ReplayResult
from replay.stack.scene import Scene, build_scene

IMAGE_TOPICS = ("/camera/image/compressed", "/camera/image")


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
                          request.force, tuple(sinks), request.steps, self.reader,
                          cpus=request.cpus)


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
    if "scenario_toml" not in reader.meta:
        return None
    learn(steps=reader.steps)
    return StibvsInput(reader)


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
    cpus: str = "auto",
) -> ReplayResult:
    """Replay one of our logs (see the module docstring); ``reader``: the log already
    opened by the caller (opening scans the whole file once); ``times``: filled with the
    wall time of each stage (``setup``: from the call to the first step, opening the log
    included; ``finish``: closing the trace); ``cpus``: ``auto``, ``1`` or ``2`` for the
    log plant (:mod:`replay.runs.cpus`)."""
    t_start = perf_counter()
    if plant not in LOG_PLANTS and plant not in PLANTS:
        raise ConfigError(f"--plant {plant!r} is not installed (known: "
                          f"{', '.join(plant_choices())})")
    asked = choose_cpus(cpus, this_machine())
    reader = reader or open_log(path)
    reader.require_steps()
    _check_frames(path, reader, plant)
    recorded = logged_scenario(reader)
    sc = recorded.replace(**overrides) if overrides else recorded
    same = same_configuration(reader, sc)
    chosen = choose_plant(plant, same, False, True)
    n = steps or sc.run.steps
    notes = [] if plant != "auto" else [_auto_note(chosen, same)]
    notes += reader.notes
    base = ReplayResult(str(path), sc.trigger.policy, recorded.trigger.policy, chosen,
                        RunResult(), None, None, notes,
                        cpus=CpuChoice(1, f"the {chosen} plant reads no log"))
    if chosen != "kinematic" and chosen not in LOG_PLANTS:
        return _replay_sim(base, sc.replace(run={"steps": n}), reader, chosen, output, force,
                           sinks)
    scene = build_scene(sc)
    engine_plant: Plant
    cmp_sink: ReproductionSink | None = None
    if chosen == "kinematic":
        engine_plant, sc = _kinematic(sc, scene, overrides, path, notes)
    engine = build_engine(sc, scene, reference_image=reference_image(reader))
    if chosen != "kinematic":
        engine_plant, cmp_sink = _on_the_log(base, reader, engine, sc, recorded, same, asked)
    all_sinks: list[Sink] = [*sinks, *([cmp_sink] if cmp_sink is not None else [])]
    writer = trace_writer(output, force, sc, str(reader.path), chosen,
                          reference=reference_image(reader)) if output else None
    if writer is not None:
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
        _decode_facts(base, engine_plant)
    if cmp_sink is not None:
        _verdict(base, cmp_sink, same)
    return base


def _decode_facts(base: ReplayResult, plant: LogPlant) -> None:
    """The log plant's decode counts, and a note with the first fault when a frame did not
    decode."""
    base.decoded, base.decode_failures = plant.frames_decoded, plant.decode_failures
    if plant.decode_failures:
        base.notes.append(f"{plant.decode_failures} frame(s) did not decode (each a bad_image "
                          f"event, not tracked); the first: {plant.first_decode_fault}")


def _kinematic(sc: Scenario, scene: Scene, overrides: Overrides, path: str | Path,
               notes: list[str]) -> tuple[Plant, Scenario]:
    """The kinematic plant and the scenario with the tracker it can feed (notes added)."""
    plant = make_plant("kinematic", sc, PlantOptions(scene=scene))
    notes.append("kinematic plant: the fast model of the scenario, not the logged run")
    sc, why = tracker_for(sc, plant, overrides, path)
    notes += [why] if why else []
    return plant, sc


def tracker_for(sc: Scenario, plant: Plant, overrides: Overrides,
                path: str | Path) -> tuple[Scenario, str]:
    """The scenario with the tracker a plant can feed: a plant without frames runs the
    ``ideal`` tracker (the true features it gives), said in the returned note, unless
    ``--tracker`` asked for one; a tracker that needs frames asked for there is one line
    naming both."""
    if plant.has_frames or sc.run.tracker == "ideal":
        return sc, ""
    run = overrides.get("run")
    asked = run.get("tracker") if isinstance(run, dict) else None
    if asked:
        raise ConfigError(f"{path}: --tracker {asked} needs frames and the {plant.name} plant "
                          "has none: use --tracker ideal, or a plant with frames (--plant "
                          "log, synthetic or sim)")
    return sc.replace(run={"tracker": "ideal"}), (
        f"the {plant.name} plant has no frames: the ideal tracker (the plant's true "
        f"features) runs instead of the scenario's {sc.run.tracker} (--tracker to choose)")


def _check_frames(path: str | Path, reader: LogReader, plant: str) -> None:
    """A :class:`LogError` when the log plant would replay a log without camera frames."""
    if plant in ("auto", "log") and not any(t in reader.topics for t in IMAGE_TOPICS):
        have = short_list(sorted(reader.topics)) or "none"
        trace = " (a replay trace?)" if reader.meta.get("kind") == "replay-trace" else ""
        raise LogError(f"{path}: no camera frames ({' or '.join(IMAGE_TOPICS)}) to replay"
                       f"{trace}; the log has: {have}")


def _auto_note(chosen: str, same: bool) -> str:
    """The note that says which plant ``--plant auto`` picked, and why."""
    why = ("the configuration matches the recording's" if same else
           "the configuration differs from the recording's and the log carries its scenario")
    return f"--plant auto picked '{chosen}': {why}"


def _on_the_log(base: ReplayResult, reader: LogReader, engine: Engine, sc: Scenario,
                recorded: Scenario, same: bool,
                cpus: CpuChoice) -> tuple[LogPlant, ReproductionSink]:
    """The log plant on ``cpus`` (with the reader child tracking the recorded trigger
    frames when the tracker allows it) and the reproduction check of the replay."""
    base.cpus = cpus
    depths = engine.estimated_depths if sc.mpc.depth == "estimated" else None
    work = (TrackRecordedTriggers(engine.tracker, sc.target.initial_features, depths)
            if cpus.reader_process and engine.tracker.image_only else None)
    lp = LogPlant(reader, reader_process=cpus.reader_process, work=work)
    base.no_verdict = nothing_recorded(reader) if same else None
    if not same:
        base.notes.append(
            f"shadow (open-loop) replay: policy {sc.trigger.policy} sees the frames of a "
            f"{recorded.trigger.policy} run; the camera moved as recorded, so its counts "
            "and errors are not what this policy would do in closed loop (use --plant sim)")
    return lp, ReproductionSink(lp, strict=same and base.no_verdict is None)


def _verdict(base: ReplayResult, cmp_sink: ReproductionSink, same: bool) -> None:
    """The comparison with the recording, and the verdict when the configuration is the
    recording's and the log has decisions to compare with."""
    cmp = cmp_sink.cmp
    base.command_diff = CommandDiff(cmp.command_diffs)  # the log's received inputs
    base.comparison = cmp
    if same and base.no_verdict:
        base.notes.append(f"no reproduction verdict: {base.no_verdict}")
    elif same:
        base.reproduced = cmp.reproduced
        if cmp.tie_at_step is not None:
            base.notes.append(f"tie at step {cmp.tie_at_step}: a trigger margin within "
                              f"tie_eps of zero; compared up to there")


def trace_writer(output: str | Path, force: bool, sc: Scenario, source: str, plant: str,
                 extra: dict[str, str] | None = None,
                 reference: np.ndarray | None = None) -> LogWriter:
    """The writer of a replay trace: a frameless stibvs log of the replayed steps, with
    what its own audit needs: the ORB tracker's reference image (``reference.png``, as a
    recording carries it) when the replay had one."""
    meta = run_meta(sc, {"plant": plant, "trace_of": source, "kind": "replay-trace",
                         **(extra or {})}, calibration_reps=TRACE_CALIBRATION_REPS)
    att = {} if reference is None else {
        "reference.png": bytes(cv2.imencode(".png", reference)[1].tobytes())}
    return LogWriter(output, meta=meta, attachments=att, image_format="none", force=force)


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
