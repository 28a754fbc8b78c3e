"""Assemble the controller stack (tracker, MPC, trigger policy) from a scenario."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from replay.config.camera import CameraModel
from replay.config.scenario import Scenario
from replay.engine.engine import Engine
from replay.facts import learn
from replay.stack.camera import CameraTracker, real_features
from replay.stack.mpc import make_mpc
from replay.stack.scene import Scene, build_scene
from replay.stack.trigger import TriggerPolicy
from replay.tracker import Tracker, make_tracker


def build_tracker(sc: Scenario, reference_image: NDArray[np.uint8] | None = None,
                  camera: CameraModel | None = None, dictionary: str = "",
                  ids: tuple[int, ...] = ()) -> Tracker:
    """The scenario's tracker (the ORB one needs the desired-pose reference image; the
    marker's dictionary and ids are the scenario's ``[marker]`` unless given).

    With ``camera`` (a real camera, see :mod:`replay.config.camera`) the tracker runs on that
    camera's frames and its output passes through the camera model to the ideal image of
    the scenario's focal length (skipped when the camera is that ideal pinhole); the ORB
    tracker's reference features (s*, ideal) are then converted to where that camera sees
    them on the reference image."""
    m = sc.mpc
    learn(tracker=sc.run.tracker)
    w, h = (camera.width, camera.height) if camera is not None else (sc.camera.width,
                                                                      sc.camera.height)
    ideal = camera is None or camera.is_pinhole(sc.camera.focal_px)
    ref = np.asarray(sc.target.desired_features, dtype=float)
    inner = make_tracker(sc.run.tracker, w, h, m.u_bounds, m.v_bounds,
                         reference_image=reference_image,
                         reference_features=ref if ideal or camera is None
                         else real_features(camera, ref, sc.camera.focal_px),
                         dictionary=dictionary or sc.marker.dictionary,
                         ids=ids or tuple(sc.marker.ids), polarity=sc.run.blob_polarity,
                         blob_residual=sc.run.blob_residual)
    if ideal or camera is None:
        return inner
    return CameraTracker(inner, camera, sc.camera.focal_px)


def build_engine(
    sc: Scenario,
    scene: Scene | None = None,
    reference_image: NDArray[np.uint8] | None = None,
    tracker: Tracker | None = None,
) -> Engine:
    """The engine for ``sc``: its tracker (or ``tracker``), MPC back-end and trigger policy."""
    scene = scene or build_scene(sc)
    tracker = tracker or build_tracker(sc, reference_image)
    mpc = make_mpc(sc, scene.z_star)
    policy = TriggerPolicy(sc.trigger.policy, sc, scene.z_star)
    engine = Engine(sc, tracker, mpc, policy, scene)
    if policy.spec.name == "event":
        engine.monitor = build_monitor(sc)
    return engine


#: the event policy's monitor window [px at 640 px width] (ours: a few times the hold
#: tube's 1.35 px): the blob tracker reads only the bounding box of the predicted points
#: grown by this and its largest dot radius (40 px), not the whole frame
MONITOR_WINDOW_PX = 8.0


def build_monitor(sc: Scenario) -> Tracker:
    """The event policy's monitor: the blob tracker with a search window of
    :data:`MONITOR_WINDOW_PX` around the prediction (replay.stack.tracking.blobs)."""
    from replay.stack.tracking.blobs import BlobTracker

    return BlobTracker(sc.camera.width, sc.camera.height,
                       window_px=MONITOR_WINDOW_PX * sc.camera.width / 640,
                       residual=sc.run.blob_residual)
