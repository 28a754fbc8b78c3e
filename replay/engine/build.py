"""Assemble the controller stack (tracker, MPC, trigger policy) from a scenario."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from replay.config.scenario import Scenario
from replay.engine.engine import Engine
from replay.stack.mpc import make_mpc
from replay.stack.scene import Scene, build_scene
from replay.stack.tracking import Tracker, make_tracker
from replay.stack.trigger import TriggerPolicy


def build_tracker(sc: Scenario, reference_image: NDArray[np.uint8] | None = None) -> Tracker:
    """The scenario's tracker (the ORB one needs the desired-pose reference image)."""
    cam, m = sc.camera, sc.mpc
    return make_tracker(sc.run.tracker, cam.width, cam.height, m.u_bounds, m.v_bounds,
                        reference_image=reference_image,
                        reference_features=np.asarray(sc.target.desired_features))


def build_engine(
    sc: Scenario,
    scene: Scene | None = None,
    reference_image: NDArray[np.uint8] | None = None,
) -> Engine:
    """The engine for ``sc``: its tracker, MPC back-end and trigger policy."""
    scene = scene or build_scene(sc)
    tracker = build_tracker(sc, reference_image)
    mpc = make_mpc(sc, scene.z_star)
    policy = TriggerPolicy(sc.trigger.policy, sc, scene.z_star)
    return Engine(sc, tracker, mpc, policy, scene.z_star)
