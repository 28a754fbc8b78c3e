"""The plant interface: what the engine runs the controller stack against.

Recording is the engine against a PyBullet plant; replay is the engine against a log
plant (or a plant rebuilt from the scenario the log carries); sweeps use the kinematic
plant. One controller implementation serves them all.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from replay.stack.scene import Scene
from replay.types import F64, Applied, JsonDict, Observation


class Plant(ABC):
    """A system the stack controls, one step of ``dt`` at a time."""

    name: str = ""
    #: the plant's observations carry frames (a plant without them feeds only the ideal
    #: tracker: its observations carry the true features)
    has_frames: bool = True
    #: the scene the plant was built on (a closed-loop plant of a scenario), None for one
    #: that plays recorded frames; a run builds its engine on it, so that one run turns
    #: its scenario into a scene once
    scene: Scene | None = None

    @abstractmethod
    def observe(self, k: int, need_image: bool) -> Observation:
        """The observation at step k. ``need_image`` is true at trigger instants; a
        plant may skip decoding or rendering the image otherwise."""

    @abstractmethod
    def apply(self, k: int, v: F64) -> Applied:
        """Apply the camera twist ``v`` [m/s, rad/s] during [k, k+1)."""

    def realised_twists(self, k: int, inputs: F64) -> F64 | None:
        """The camera twists [m/s, rad/s] the plant would realise at steps k, k+1, ... if
        it received ``inputs`` (d, 6) open loop from its state now, by its own kinematic
        model (joint-rate and position limits, singularities; no disturbance: that is the
        xi model's), without moving; None for a plant without such a model."""
        return None

    def actuation_map(self, k: int) -> F64 | None:
        """The 6x6 map from a commanded camera twist to the one the plant realises, by its
        kinematic model linearised at its state now (the OCP's with ``mpc.actuation =
        "plant"``); None for a plant that realises what it is sent (the identity)."""
        return None

    def joint_rate_map(self, k: int) -> F64 | None:
        """The (m, 6) joint rates [m/s or rad/s] per unit camera twist the plant's
        resolved-rate controller commands at its state now, one row per joint of
        ``mpc.joint_rate_limits`` (the OCP's rows in the realisable set through the Jacobian);
        None for a plant without joints."""
        return None

    def recorded_command(self, k: int) -> F64 | None:
        """The input the robot really received during step k [m/s, rad/s], when the plant
        knows it (a log: the recorded command; a bag: its twist topic); None for a plant
        that applies the controller's command itself."""
        return None

    def info(self) -> JsonDict:
        """Plant facts for the log's metadata (renderer, URDF, ...)."""
        return {"plant": self.name}

    def attachments(self) -> dict[str, bytes]:
        """Files a recording on this plant carries (e.g. the robot's URDF), by name."""
        return {}

    def reference_image(self) -> NDArray[np.uint8] | None:
        """The frame at the desired pose (the ORB tracker's reference), if the plant can
        render it."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook, most plants hold nothing
        """Release resources."""
