"""PyBullet failures end in one line on stderr and exit 2 (``SimError``), not a traceback:
EGL missing under ``--renderer egl``, no physics client, a URDF PyBullet rejects."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pybullet
import pytest

from sim_recorder import world
from sim_recorder.cli import main

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "datasets" / "scenarios" / "paper.toml"


def _fail(*_: Any, **__: Any) -> Any:
    raise pybullet.error("a fault injected by the test")


CASES: dict[str, tuple[Callable[[pytest.MonkeyPatch], None], str, str]] = {
    "egl_loader_missing": (lambda mp: mp.setattr(world.pkgutil, "get_loader", lambda _: None),
                           "egl", "--renderer egl: the eglRenderer plugin could not be loaded"),
    "egl_plugin_fails": (lambda mp: mp.setattr(world.p, "loadPlugin", _fail),
                         "egl", "--renderer egl: the eglRenderer plugin could not be loaded"),
    "no_physics_client": (lambda mp: mp.setattr(world.p, "connect", _fail),
                          "tiny", "PyBullet could not start a physics client"),
    "urdf_rejected": (lambda mp: mp.setattr(world.p, "loadURDF", _fail),
                      "tiny", "the robot URDF does not load in PyBullet"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_pybullet_failure_is_one_line_exit_2(case: str, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    patch, renderer, text = CASES[case]
    patch(monkeypatch)
    out = tmp_path / "run.mcap"
    code = main(["--scenario", str(PAPER), "--renderer", renderer, "--width", "160",
                 "--steps", "2", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"stibvs-record: error: {text}"), err
    assert "Traceback" not in err
    assert not out.exists() and not Path(f"{out}.partial").exists()
