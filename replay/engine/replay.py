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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from replay.config.scenario import Scenario, scenario_from_text
from replay.engine.build import build_engine
from replay.engine.engine import Sink, WriterSink
from replay.engine.plant import Plant
from replay.engine.record import record_run
from replay.engine.reproduce import Comparison, ReproductionSink
from replay.engine.summary import RunResult
from replay.errors import ConfigError, LogError
from replay.log import LogReader, LogWriter, open_log
from replay.log.provenance import run_meta
from replay.plants.logplant import LogPlant
from replay.plants.registry import PLANTS, PlantOptions, make_plant
from replay.stack.scene import build_scene

#: plants that are not closed-loop plants of the registry
LOG_PLANTS = ("auto", "log")


def plant_choices() -> list[str]:
    """``--plant`` choices: ``auto``, ``log`` and every registered closed-loop plant."""
    return [*LOG_PLANTS, *PLANTS.names()]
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

    @property
    def final_error(self) -> float | None:
        """The final error [px] when there is one (its source: ``result.error_source``)."""
        r = self.result
        return r.final_error_px if r.error_source and math.isfinite(r.final_error_px) else None

    @property
    def tracked_nothing(self) -> bool:
        """No step had a tracked feature."""
        return self.result.tracked_steps == 0

    def nothing_line(self) -> str:
        """The one line of a replay that tracked nothing, with the first reason."""
        why = self.result.first_loss or "no frame reached the tracker"
        return f"tracked nothing in {self.result.steps} steps: {why}"

    def to_dict(self) -> dict[str, Any]:
        r = self.result
        d: dict[str, Any] = {
            "log": self.log, "policy": self.policy, "recorded_policy": self.recorded_policy,
            "plant": self.plant, "steps": r.steps, "tracked_steps": r.tracked_steps,
            "vta_calls": r.vta_calls, "mpc_solves": r.mpc_solves,
            "final_error_px": self.final_error,
            "error_source": r.error_source if self.final_error is not None else None,
            "decoded": self.decoded, "decode_failures": self.decode_failures,
            "first_loss": r.first_loss or None,
            "reproduced": self.reproduced,
            "diverged_at_step": self.comparison.diverged_at_step if self.comparison else None,
            "vta_ms_total": r.vta_ms_total, "mpc_ms_total": r.mpc_ms_total,
            "decode_ms_total": r.decode_ms_total, "reduction": r.reduction,
            "uncertified": r.uncertified, "d_hist": r.to_dict()["d_hist"], "events": r.events,
            "notes": self.notes + r.notes, "output": self.output,
        }
        if self.comparison is not None:
            d["comparison"] = self.comparison.to_dict()
        return d


def logged_scenario(reader: LogReader) -> Scenario:
    """The scenario a log carries (validated like a file)."""
    text = reader.scenario_text
    if not text:
        raise ConfigError(f"{reader.path}: the log carries no scenario; pass --scenario")
    return scenario_from_text(text, f"{reader.path} (embedded scenario)")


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
    overrides: dict[str, dict[str, Any]],
    plant: str = "auto",
    output: str | Path | None = None,
    force: bool = False,
    sinks: tuple[Sink, ...] = (),
    steps: int | None = None,
    reader: LogReader | None = None,
) -> ReplayResult:
    """Replay one of our logs (see the module docstring); ``reader``: the log already
    opened by the caller (opening scans the whole file once)."""
    if plant not in LOG_PLANTS and plant not in PLANTS:
        raise ConfigError(f"--plant {plant!r} is not installed (known: "
                          f"{', '.join(plant_choices())})")
    reader = reader or open_log(path)
    if plant in ("auto", "log") and not any(t in reader.topics for t in IMAGE_TOPICS):
        have = ", ".join(sorted(reader.topics)) or "none"
        trace = " (a replay trace?)" if reader.meta.get("kind") == "replay-trace" else ""
        raise LogError(f"{path}: no camera frames ({' or '.join(IMAGE_TOPICS)}) to replay"
                       f"{trace}; the log has: {have}")
    recorded = logged_scenario(reader)
    sc = recorded.replace(**overrides) if overrides else recorded
    rec_hash = reader.meta.get("controller_hash", recorded.controller_hash())
    same = sc.controller_hash() == rec_hash
    chosen = choose_plant(plant, same, False, True)
    n = steps or sc.run.steps
    notes = []
    if plant == "auto":
        why = ("the configuration matches the recording's" if same else
               "the configuration differs from the recording's and the log carries its "
               "scenario")
        notes.append(f"--plant auto picked '{chosen}': {why}")
    if reader.truncated_at is not None:
        notes.append(f"the log is truncated: {reader.truncated_at}")
    base = ReplayResult(str(path), sc.trigger.policy, recorded.trigger.policy, chosen,
                        RunResult(), None, None, notes)
    engine_plant: Plant
    cmp_sink: ReproductionSink | None = None
    if chosen == "kinematic":
        engine_plant = make_plant("kinematic", sc)
        notes.append("kinematic plant: the fast model of the scenario, not the logged run")
    elif chosen not in LOG_PLANTS:
        return _replay_sim(base, sc, reader, chosen, output, force, sinks)
    else:
        lp = LogPlant(reader)
        engine_plant = lp
        cmp_sink = ReproductionSink(lp, strict=same)
        if not same:
            notes.append(
                f"shadow (open-loop) replay: policy {sc.trigger.policy} sees the frames of a "
                f"{recorded.trigger.policy} run; the camera moved as recorded, so its counts "
                "and errors are not what this policy would do in closed loop (use --plant sim)")
    scene = build_scene(sc)
    engine = build_engine(sc, scene, reference_image=reference_image(reader))
    all_sinks: list[Sink] = list(sinks)
    if cmp_sink is not None:
        all_sinks.append(cmp_sink)
    writer = trace_writer(output, force, sc, str(reader.path), chosen) if output else None
    if writer is not None:
        all_sinks.append(WriterSink(writer, frames=False))
    try:
        base.result = engine.run(engine_plant, n, sinks=all_sinks)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        base.output = str(writer.finish())
    if isinstance(engine_plant, LogPlant):
        base.decoded = engine_plant.frames_decoded
        base.decode_failures = engine_plant.decode_failures
    if cmp_sink is not None and same:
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
                         **(extra or {})})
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
