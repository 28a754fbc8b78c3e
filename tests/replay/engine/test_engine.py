"""The engine's handling of plants that cannot serve the configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.engine.build import build_engine
from replay.errors import ConfigError
from replay.plants.kinematic import KinematicPlant
from replay.types import Observation

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


class _NoDepth(KinematicPlant):
    """Features but no depths, like a real robot's bag."""

    name = "nodepth"

    def observe(self, k: int, need_image: bool) -> Observation:
        o = super().observe(k, need_image)
        return Observation(k=o.k, t_ns=o.t_ns, features=o.features, truth=o.truth)


def test_known_depth_without_depths_is_a_config_error() -> None:
    sc = load_scenario(PAPER).replace(mpc={"depth": "known"}, run={"tracker": "ideal"})
    with pytest.raises(ConfigError, match="needs measured depths"):
        build_engine(sc).run(_NoDepth(sc), 3)


def test_known_depth_runs_with_depths() -> None:
    sc = load_scenario(PAPER).replace(mpc={"depth": "known"}, run={"tracker": "ideal",
                                                                    "steps": 5})
    res = build_engine(sc).run(KinematicPlant(sc), 5)
    assert res.steps == 5 and res.mpc_solves >= 1 and np.isfinite(res.final_error_px)
