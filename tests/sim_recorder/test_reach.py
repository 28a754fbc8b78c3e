"""How close the arm can bring the camera to s*: the paper's goal is reachable exactly,
border's lies outside the arm's reach (its camera would have to rise further than the
straight arm lifts it); the search moves nothing for good; ``stibvs-record --reach``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import Scenario, load_scenario
from sim_recorder import SimPlant
from sim_recorder.cli import main
from sim_recorder.reach import closest_reachable

ROOT = Path(__file__).resolve().parents[2]


def _scenario(name: str) -> Scenario:
    return load_scenario(ROOT / "datasets" / "scenarios" / f"{name}.toml")


def test_the_papers_goal_is_reachable_and_the_joints_come_back() -> None:
    sc = _scenario("paper")
    with SimPlant(sc, renderer="tiny") as pl:
        before = pl.features_now()[0]
        got = closest_reachable(pl, sc, starts=4)
        assert np.array_equal(pl.features_now()[0], before)  # home again
    assert got.error_px < 1e-3 and got.home_error_px > 100.0
    assert got.rms_px == pytest.approx(got.error_px / np.sqrt(8))


def test_borders_goal_is_out_of_reach() -> None:
    """Measured: 2.640 px (0.933 px RMS) from every start, the arm straight (joints 2 and 3
    at 0): the certified runs of border end 0.94 px RMS from s*, as close as it gets."""
    sc = _scenario("border")
    with SimPlant(sc, renderer="tiny") as pl:
        got = closest_reachable(pl, sc, starts=8)
    assert 0.9 < got.rms_px < 1.0
    assert np.abs(got.joints[4:6]).max() < 1e-2  # the elbow straight


def test_reach_on_the_command_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "border", "--reach", "--renderer", "tiny", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["scenario"] == "border" and js["exit_code"] == 0 and js["starts"] == 30
    assert 0.9 < js["rms_px"] < 1.0 and len(js["joints"]) == 8
    assert main(["--scenario", "border"]) == 2  # neither a log nor --reach
