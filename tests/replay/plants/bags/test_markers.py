"""Bags of a camera looking at a marker of any searched dictionary replay with ``--tracker
aruco`` (or ``apriltag``) and ``--desired-from-frame -1`` alone; the marker flags choose
the dictionary, the id and the size (z* by PnP)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay.cli.main import main
from replay.plants.bags.synth import GOAL, SIDE_M, write_bag


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, object]]:
    capsys.readouterr()
    code = main([*argv, "--json"])
    return code, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize(("kind", "tracker", "dictionary", "marker_id"), [
    ("ros1", "aruco", "DICT_5X5_1000", 317),
    ("ros2-sqlite3", "apriltag", "DICT_APRILTAG_36h11", 205),
])
def test_marker_of_a_large_dictionary_replays_with_no_other_flag(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str, tracker: str,
        dictionary: str, marker_id: int) -> None:
    bag = write_bag(tmp_path / "m.bag" if kind == "ros1" else tmp_path / "m", kind,
                    "pinhole", frames=10, dictionary=dictionary, marker_id=marker_id)
    code, d = _run(capsys, str(bag), "--tracker", tracker, "--desired-from-frame", "-1")
    assert code == 0
    # the trigger runs the tracker at its own instants: every call finds the marker
    assert d["steps"] == 10 and d["tracked_steps"] == d["vta_calls"] >= 1
    assert d["decode_failures"] == 0
    note = next(n for n in d["notes"] if str(n).startswith("marker from frame 9"))
    assert f": {dictionary} id {marker_id} (ids seen: [{marker_id}];" in str(note)


def test_marker_flags_give_the_dictionary_id_and_size(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "m.bag", "ros1", "pinhole", frames=8,
                    dictionary="DICT_6X6_1000", marker_id=640)
    code, d = _run(capsys, str(bag), "--tracker", "aruco", "--desired-from-frame", "-1",
                   "--marker-dict", "6x6_1000", "--marker-id", "640",
                   "--marker-size", str(SIDE_M))
    assert code == 0 and d["steps"] == 8 and d["tracked_steps"] == d["vta_calls"] >= 1
    depth = next(str(n) for n in d["notes"] if "p* by PnP on the 0.1 m marker" in str(n))
    z = float(depth.split("p* by PnP on the 0.1 m marker (z = ")[1].split(" m)")[0])
    assert z == pytest.approx(GOAL[2], abs=0.005)
    code, d = _run(capsys, str(bag), "--tracker", "aruco", "--desired-from-frame", "-1",
                   "--marker-id", "7")
    assert code == 3
    assert "marker 7 (DICT_6X6_1000) not found; found ids [640]" in str(d["error"])


@pytest.mark.parametrize(("flag", "value", "message"), [
    ("--marker-id", "1,2", "argument --marker-id: '1,2': one id or four, comma-separated, >= 0"),
    ("--marker-size", "-0.1", "--marker-size -0.1: the marker's side in metres, in (0, 100]"),
    ("--marker-dict", "DICT_9X9_9", "marker dictionary 'DICT_9X9_9' is not one of"),
])
def test_bad_marker_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str,
                          value: str, message: str) -> None:
    bag = write_bag(tmp_path / "m.bag", "ros1", "pinhole", frames=4)
    code, d = _run(capsys, str(bag), "--tracker", "aruco", "--desired-from-frame", "-1",
                   flag, value)
    assert code == 2 and message in str(d["error"])
