"""Record a scenario with the PyBullet YouBot: :func:`replay.runs.record.record_run`
against :class:`~sim_recorder.world.SimPlant` (see there for what a recording holds)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from replay.config.scenario import Scenario
from replay.engine.engine import Sink, StageTimes
from replay.engine.plant import Plant
from replay.errors import LogError
from replay.plants.registry import PlantOptions
from replay.runs.record import RecordResult, record_run
from sim_recorder.world import SimPlant

__all__ = ["RecordResult", "record", "sim_plant"]


def sim_plant(sc: Scenario, options: PlantOptions) -> Plant:
    """The PyBullet YouBot world of the scenario (the ``sim`` plant of the registry)."""
    return SimPlant(sc, renderer=options.renderer, robot_urdf=options.urdf)


def record(
    sc: Scenario,
    out: str | Path,
    force: bool = False,
    renderer: str = "auto",
    image_format: str = "mono8",
    sinks: tuple[Sink, ...] = (),
    plant_factory: Callable[[Scenario], Plant] | None = None,
    times: StageTimes | None = None,
) -> RecordResult:
    """Run ``sc`` (its policy, steps, seed, tracker) on the PyBullet plant into ``out``
    (``times``: :func:`~replay.runs.record.record_run`'s)."""
    if Path(out).exists() and not force:
        raise LogError(f"{out}: exists, use --force")
    plant = plant_factory(sc) if plant_factory else SimPlant(sc, renderer=renderer)
    return record_run(sc, out, plant, force=force, image_format=image_format, sinks=sinks,
                      times=times)
