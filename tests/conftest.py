"""Shared fixtures: one short real recording (PyBullet + the stack), made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.config.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]


def small_scenario(policy: str = "self", steps: int = 30, width: int = 160) -> Scenario:
    from replay.config.scenario import scaled

    sc = scaled(load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml"), width)
    return sc.replace(run={"steps": steps}, trigger={"policy": policy})


@pytest.fixture(scope="session")
def recorded_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_recorder.record import record

    out = tmp_path_factory.mktemp("rec") / "small-self.mcap"
    record(small_scenario(), out)
    return out


@pytest.fixture(scope="session")
def recorded_png_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same recording with PNG frames (``/camera/image/compressed``)."""
    from sim_recorder.record import record

    out = tmp_path_factory.mktemp("rec") / "small-self-png.mcap"
    record(small_scenario(), out, image_format="png")
    return out
