"""Record: the engine against a closed-loop plant, every step into one MCAP log.

The tracker and the MPC run only at trigger instants (the compute the self-triggered
scheme saves); every frame is logged anyway, as ground truth for the audit, and the
``/stibvs/step`` message marks the frames the controller used. The log is written behind
the loop, in a second thread (:class:`~replay.log.writer_thread.WriterThread`): the plant renders
the next frame while the last one is converted and written. The log is written to
``OUT.partial`` and renamed to ``OUT`` when complete; Ctrl-C finishes a valid, shorter
log; a killed process leaves ``OUT.partial``, readable up to its last complete chunk.

The plant comes from the caller (``stibvs-record`` builds the PyBullet plant; workflows
and ``stibvs-replay --plant sim`` take it from :data:`replay.plants.registry.PLANTS`).
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

import cv2

from replay.config.scenario import Scenario
from replay.engine.build import build_engine
from replay.engine.engine import Sink, StageTimes, WriterSink
from replay.engine.plant import Plant
from replay.engine.summary import RunResult
from replay.errors import LogError
from replay.log import LogWriter
from replay.log.provenance import run_meta
from replay.log.writer_thread import WriterThread
from replay.stack.scene import build_scene
from replay.types import JsonDict

#: what ``signal.signal`` returns and takes: a handler, SIG_DFL/SIG_IGN, or None
SigHandler = Callable[[int, FrameType | None], object] | int | signal.Handlers | None


@dataclass
class RecordResult:
    """A finished (or interrupted) recording."""

    path: Path
    result: RunResult
    renderer: str
    interrupted: bool
    wall_s: float
    encode_ms_total: float
    meta: dict[str, str] = field(default_factory=dict)
    #: wall time [ms] of each step's write in the writer thread
    write_ms: tuple[float, ...] = ()

    def to_dict(self) -> JsonDict:
        d: JsonDict = {
            "log": str(self.path), "renderer": self.renderer, "interrupted": self.interrupted,
            "wall_s": self.wall_s, "encode_ms_total": self.encode_ms_total,
            "policy": self.meta.get("policy", ""), "scenario": self.meta.get("scenario", "")}
        d.update(self.result.to_dict())
        return d


def log_meta(sc: Scenario, plant: Plant, extra: dict[str, str] | None = None) -> dict[str, str]:
    """The metadata record of a log: the full scenario, its hash, the run's provenance."""
    return run_meta(sc, {**{k: str(v) for k, v in plant.info().items()}, **(extra or {})})


def record_run(
    sc: Scenario,
    out: str | Path,
    plant: Plant,
    force: bool = False,
    image_format: str = "mono8",
    sinks: tuple[Sink, ...] = (),
    times: StageTimes | None = None,
) -> RecordResult:
    """Run ``sc`` (its policy, steps, seed, tracker) on ``plant`` into the log ``out``;
    ``image_format``: the frames' format (``mono8``, as ``stibvs-record``, ``png`` or
    ``raw``); ``times``: filled with the loop's stage times (:class:`StageTimes`; the log's sink
    is ``WriterSink``: the hand-over to the writer thread). The plant is closed when
    the run ends."""
    out = Path(out)
    try:
        if out.exists() and not force:
            raise LogError(f"{out}: exists, use --force")
        return _record(sc, out, force, plant, image_format, sinks, times)
    finally:
        plant.close()


def _record(sc: Scenario, out: Path, force: bool, plant: Plant, image_format: str,
            sinks: tuple[Sink, ...], times: StageTimes | None) -> RecordResult:
    scene = plant.scene or build_scene(sc)
    ref_img = plant.reference_image()
    engine = build_engine(sc, scene, reference_image=ref_img)
    meta = log_meta(sc, plant, {"plant": plant.name})
    atts = {"scenario.toml": meta["scenario_toml"].encode(), **plant.attachments()}
    if ref_img is not None:
        atts["reference.png"] = cv2.imencode(".png", ref_img)[1].tobytes()
    writer = LogWriter(out, meta=meta, attachments=atts, image_format=image_format, force=force,
                       width=sc.camera.width, height=sc.camera.height,
                       focal_px=sc.camera.focal_px)
    thread = WriterThread(writer)
    stop = Interrupt()
    t0 = time.perf_counter()
    try:
        with stop:
            all_sinks = (WriterSink(thread, frames=True), *sinks)
            res = engine.run(plant, sc.run.steps, sinks=all_sinks, stop=stop, times=times)
    except BaseException:
        thread.abort()
        raise
    path = thread.finish()
    if stop.hit:
        res.notes.append(f"interrupted by Ctrl-C: the log is valid and holds {res.steps} steps")
    return RecordResult(path, res, str(plant.info().get("renderer", "")), stop.hit,
                        time.perf_counter() - t0, writer.encode_ms_total, meta,
                        tuple(thread.write_ms))


class Interrupt:
    """SIGINT turns a flag on; the engine stops at the next step and the log is finished."""

    def __init__(self) -> None:
        self.hit = False
        self._old: SigHandler = None

    def __call__(self) -> bool:
        return self.hit

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        self.hit = True

    def __enter__(self) -> Interrupt:
        try:
            self._old = signal.signal(signal.SIGINT, self._handler)
        except ValueError:  # not the main thread
            self._old = None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)

