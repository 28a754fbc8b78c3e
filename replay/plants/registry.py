"""The plant registry: closed-loop plants built from a scenario (``kinematic`` here, the
PyBullet ``sim`` plant from ``sim_recorder`` through the ``stibvs.plants`` entry point).

A plant factory takes the scenario and :class:`PlantOptions` and returns a
:class:`~replay.engine.plant.Plant`. The log and bag plants are not in this registry:
they are built from a log, not from a scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:  # numpy loads with a plant, not with the list of names (--help)
    from replay.config.scenario import Scenario
    from replay.engine.plant import Plant
    from replay.stack.scene import Scene
from replay.registry import Registry


@dataclass(frozen=True)
class PlantOptions:
    """What a closed-loop plant may need beyond the scenario.

    ``renderer``: "auto", "egl" or "tiny" (plants that render); ``urdf``: the robot
    description a log carries (its text), used instead of the packaged one; ``scene``: the
    scenario's scene when the caller has built it already (else the plant builds it).
    """

    renderer: str = "auto"
    urdf: str | None = None
    scene: Scene | None = None


class PlantFactory(Protocol):
    """Builds a plant for a scenario."""

    def __call__(self, sc: Scenario, options: PlantOptions) -> Plant: ...


PLANTS: Registry[PlantFactory] = Registry("plant", "stibvs.plants")


def kinematic_plant(sc: Scenario, options: PlantOptions) -> Plant:
    """The fast kinematic plant of the scenario (exact rigid motion, true depth)."""
    from replay.plants.kinematic import KinematicPlant

    return KinematicPlant(sc, options.scene)


def synthetic_plant(sc: Scenario, options: PlantOptions) -> Plant:
    """The kinematic plant with rendered frames of the 4-dot target (no PyBullet)."""
    from replay.plants.synthetic import SyntheticPlant

    return SyntheticPlant(sc, options.scene)


PLANTS.register("kinematic", kinematic_plant, "the fast kinematic plant of the scenario")
PLANTS.register("synthetic", synthetic_plant,
                "the kinematic plant with rendered frames of the 4-dot target")


def make_plant(name: str, sc: Scenario, options: PlantOptions | None = None) -> Plant:
    """The closed-loop plant ``name`` for ``sc``; a :class:`ConfigError` naming the
    installed plants when it is not installed."""
    return PLANTS.get(name)(sc, options or PlantOptions())


#: the ``--plant`` choices that are not closed-loop plants of the registry (the log itself)
LOG_PLANTS = ("auto", "log")


def plant_choices() -> list[str]:
    """``--plant`` choices: ``auto``, ``log`` and every registered closed-loop plant."""
    return [*LOG_PLANTS, *PLANTS.names()]
