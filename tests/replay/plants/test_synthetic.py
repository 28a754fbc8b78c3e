"""The synthetic plant: kinematic motion with rendered frames, closed loop with the blob
tracker (the tracker sees images, not the plant's features)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.config.scenario import load_scenario, scaled
from replay.engine.build import build_engine
from replay.plants.registry import make_plant
from replay.plants.synthetic import SyntheticPlant

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def test_frames_show_the_true_projection() -> None:
    sc = scaled(load_scenario(PAPER), 320).replace(run={"tracker": "blobs"})
    plant = make_plant("synthetic", sc)
    assert isinstance(plant, SyntheticPlant)
    obs = plant.observe(0, need_image=True)
    assert obs.image is not None and obs.image.shape == (240, 320, 3)
    assert obs.features is None and obs.truth is not None
    engine = build_engine(sc)
    tr = engine.tracker.track(obs, obs.truth.features)
    assert tr.ok and np.max(np.abs(tr.features - obs.truth.features)) < 0.3
    assert plant.observe(1, need_image=False).image is not None  # every frame, as the sim


def test_closed_loop_with_the_blob_tracker_converges() -> None:
    sc = scaled(load_scenario(PAPER), 320).replace(
        run={"tracker": "blobs", "steps": 120}, trigger={"policy": "periodic"})
    res = build_engine(sc).run(make_plant("synthetic", sc), sc.run.steps)
    assert res.vta_calls == 120 and res.tracker_losses == 0
    assert res.final_error_px_truth < 1.0
