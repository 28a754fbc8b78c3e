"""Faults ``make fuzz`` found in bags, each one line naming the bag: a camera info whose
figures give no valid scenario, and a bag whose index counts more frames than it holds."""

from __future__ import annotations

from pathlib import Path

import pytest

from replay.cli.main import main
from replay.config.camera import CameraModel
from replay.plants.bags import synth


def test_an_absurd_camera_info_names_the_bag(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    absurd = CameraModel(320, 240, (300.0, 0.0, 159.5, 0.0, 2e7, 119.5, 0.0, 0.0, 1.0),
                         "plumb_bob", (0.0, 0.0, 0.0, 0.0, 0.0), "synthetic")
    monkeypatch.setitem(synth.CAMERAS, "absurd", absurd)
    bag = synth.write_bag(tmp_path / "b", "ros2-mcap", "absurd", "jpeg", True, 2)
    assert main([str(bag), "--tracker", "aruco", "--desired-from-frame", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(
        f"stibvs-replay: error: {bag}: the camera of camera info on /cam/camera_info "
        "(320x240 px, fx 300, fy 2e+07 px) gives no valid scenario: override: key "
        "'camera.focal_px' = ")
    assert "\n" not in err
