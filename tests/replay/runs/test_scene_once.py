"""A run turns its scenario into a scene once: the plant, the engine and the run share it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import replay.plants.kinematic
import replay.plants.synthetic  # loaded before the fixture patches its imports
import replay.stack.scene
import sim_recorder.world  # noqa: F401 - loaded before the fixture patches its imports
from replay.plants.registry import make_plant
from replay.runs.log import replay_log
from replay.runs.record import record_run
from tests.conftest import small_scenario


@pytest.fixture
def scene_calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every call of :func:`replay.stack.scene.build_scene`, by the module that made it
    (each loaded module that imported the function gets the counting one)."""
    real = replay.stack.scene.build_scene
    calls: list[str] = []

    def counting(sc: object) -> replay.stack.scene.Scene:
        calls.append(sys._getframe(1).f_globals["__name__"])
        return real(sc)  # type: ignore[arg-type]

    for mod in list(sys.modules.values()):
        if mod is not replay.stack.scene and getattr(mod, "build_scene", None) is real:
            monkeypatch.setattr(mod, "build_scene", counting)
    return calls


@pytest.mark.parametrize(("plant", "builder"), [("kinematic", "replay.plants.kinematic"),
                                                ("synthetic", "replay.plants.kinematic"),
                                                ("sim", "sim_recorder.world")])
def test_a_recording_builds_one_scene(tmp_path: Path, scene_calls: list[str],
                                      plant: str, builder: str) -> None:
    sc = small_scenario(steps=3)
    scene_calls.clear()
    p = make_plant(plant, sc)
    try:
        rr = record_run(sc, tmp_path / "run.mcap", p)
    finally:
        p.close()
    assert rr.result.steps == 3
    assert scene_calls == [builder]


def test_a_log_replay_builds_one_scene(recorded_log: Path, scene_calls: list[str]) -> None:
    scene_calls.clear()
    assert replay_log(recorded_log, {}, plant="log", cpus="1").reproduced is True
    assert scene_calls == ["replay.runs.log"]


def test_a_kinematic_replay_builds_one_scene(recorded_log: Path,
                                            scene_calls: list[str]) -> None:
    scene_calls.clear()
    assert replay_log(recorded_log, {}, plant="kinematic").result.steps == 30
    assert scene_calls == ["replay.runs.log"]
