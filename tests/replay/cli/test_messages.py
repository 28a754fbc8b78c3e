"""The one-line messages of real bags and of what is passed where a log is read: each names
the file and the fault and says what to do (exact texts), and ``--json`` prints one
object with the error and the exit code in every case."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from replay.cli.main import main as replay
from replay.cli.scenario import main as scenario
from replay.plants.bags.export import open_writer
from replay.plants.bags.synth import write_bag
from verify.cli import main as verify


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ROS 1 bag: 6 frames, 0.5 s, of marker 7 (DICT_4X4_50) with camera info."""
    return write_bag(tmp_path_factory.mktemp("b") / "m.bag", "ros1", "pinhole", frames=6)


def _json(capsys: pytest.CaptureFixture[str], fn: object, argv: list[str]
          ) -> tuple[int, dict[str, object], str]:
    capsys.readouterr()
    code = fn([*argv, "--json"])  # type: ignore[operator]
    out, err = capsys.readouterr()
    lines = out.strip().splitlines()
    assert len(lines) == 1
    d = json.loads(lines[0])
    assert d["exit_code"] == code
    return code, d, err


def _line(capsys: pytest.CaptureFixture[str], fn: object, argv: list[str]) -> tuple[int, str]:
    capsys.readouterr()
    code = fn(argv)  # type: ignore[operator]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    return code, err[0]


def test_json_in_every_case(bag: Path, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    code, d, _ = _json(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-frame", "-1"])
    assert code == 0 and d["error"] is None and d["input_format"] == "ros1"
    code, d, _ = _json(capsys, replay, [str(bag), "--desired-from-frame", "9"])
    assert code == 2
    assert d["error"] == ("--desired-from-frame 9: the image topic has 6 frames (0 to 5, "
                          "or -1 to -6)")
    assert d["topics"] == {"/cam/camera_info": "sensor_msgs/msg/CameraInfo",
                           "/cam/image/compressed": "sensor_msgs/msg/CompressedImage"}
    assert (d["frames"], d["image_topic"], d["tracker"]) == (6, "/cam/image/compressed", "aruco")
    code, d, _ = _json(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-frame", "-1", "--marker-id", "3"])
    assert code == 3 and str(d["error"]).startswith("tracked nothing: ")
    code, d, _ = _json(capsys, replay, [str(bag), "--steps", "x"])
    assert code == 2 and "argument --steps: invalid int value: 'x'" in str(d["error"])
    code, d, _ = _json(capsys, verify, ["audit", str(tmp_path / "none.mcap")])
    assert code == 2 and d["command"] == "audit" and d["results"] == {}


def test_output_into_a_missing_folder(bag: Path, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "missing_dir" / "x.toml"
    code, line = _line(capsys, scenario, ["from-bag", str(bag), "-o", str(out)])
    assert code == 2
    assert line == (f"stibvs-scenario: error: -o {out}: the folder {out.parent} does not "
                    "exist; create it first or pass a path in an existing folder")
    code, line = _line(capsys, replay, [str(bag), "--desired-from-frame", "-1",
                                         "-o", str(tmp_path / "nope" / "t.mcap")])
    assert code == 2 and "t.mcap: the folder" in line and ".partial" not in line


def test_empty_camera_info_topic_takes_the_scenarios_camera(
        bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, d, _ = _json(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-frame", "-1", "--camera-info-topic", ""])
    assert code == 0
    assert any(str(n).startswith("--camera-info-topic '' (the scenario's camera): the "
                                 "scenario's camera 640x480 px") for n in d["notes"])


def test_camera_mismatch_without_camera_info(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "f.bag", "ros1", "fisheye", frames=3, camera_info=False)
    code, line = _line(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-frame", "-1"])
    assert code == 2
    assert line == (
        f"stibvs-replay: error: {bag}: no camera_info found (/cam/image/camera_info, "
        "/cam/camera_info, /camera_info looked for) and no [intrinsics], and the frames on "
        "/cam/image/compressed are 848x800 px while the scenario's camera is 640x480 px; "
        "pass --camera-info-topic with the camera info of these frames, an [intrinsics] "
        "table in --topic-map, or a --scenario for this camera")


def test_bag_without_image_topics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "noimg.bag"
    w, msgs = open_writer(p, "ros1")
    try:
        conn = w.add_connection("/cmd/twist", "geometry_msgs/msg/TwistStamped",
                                typestore=msgs.ts)
        import numpy as np

        w.write(conn, 5, msgs.serialize(msgs.twist(np.zeros(6), 5)))
    finally:
        w.close()
    code, line = _line(capsys, replay, [str(p), "--desired-from-frame", "-1"])
    assert code == 2
    assert line == (f"stibvs-replay: error: {p}: the bag has no image topics "
                    "(sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage); its topics: "
                    "/cmd/twist (geometry_msgs/msg/TwistStamped)")


def test_audit_of_a_bag_a_sqlite_file_and_a_folder(
        bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, line = _line(capsys, verify, ["audit", str(bag)])
    assert code == 2
    assert line == (f"stibvs-verify: error: {bag}: a ROS 1 bag: a bag is replayed first "
                    f"(stibvs-replay {bag} -o trace.mcap) and the trace audited then "
                    "(stibvs-verify audit trace.mcap)")
    db = write_bag(tmp_path / "r2", "ros2-sqlite3", "pinhole", frames=2)
    lite = tmp_path / "lite.bag"
    lite.write_bytes(next(db.glob("*.db3")).read_bytes())
    code, line = _line(capsys, replay, [str(lite), "--desired-from-frame", "-1"])
    assert code == 2
    assert line == (f"stibvs-replay: error: {lite}: an SQLite file (a ROS 2 bag's storage) "
                    "named *.bag: rename it to *.db3")
    code, line = _line(capsys, verify, ["audit", str(lite)])
    assert line.endswith(f"{lite}: an SQLite file (a ROS 2 bag's storage): a bag is replayed "
                         f"first (stibvs-replay {lite} -o trace.mcap) and the trace audited "
                         "then (stibvs-verify audit trace.mcap)")
    code, line = _line(capsys, verify, ["audit", str(tmp_path)])
    assert code == 2
    assert line == (f"stibvs-verify: error: {tmp_path}: a folder; logs are files: our "
                    "recordings and stibvs-replay -o traces (*.mcap): pass them, e.g. "
                    f"{tmp_path}/*.mcap ({tmp_path} has no *.mcap file)")
    code, line = _line(capsys, verify, ["audit", str(db)])
    assert line.endswith(f"{db}: a ROS 2 bag folder: a bag is replayed first (stibvs-replay "
                         f"{db} -o trace.mcap) and the trace audited then (stibvs-verify "
                         "audit trace.mcap)")


@pytest.mark.parametrize(("t", "message"), [
    ("2", "--desired-from-time 2: /cam/image/compressed is 0.500 s long (from 0 to 0.500 s "
          "after its first frame; negative: before the last)"),
    ("-0.6", "--desired-from-time -0.6: /cam/image/compressed is 0.500 s long (from 0 to "
             "0.500 s after its first frame; negative: before the last)"),
])
def test_desired_from_time_outside_the_bag(bag: Path, capsys: pytest.CaptureFixture[str],
                                           t: str, message: str) -> None:
    code, line = _line(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-time", t])
    assert (code, line) == (2, f"stibvs-replay: error: {message}")


def test_policy_and_tracker_named(bag: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, line = _line(capsys, replay, [str(bag), "--tracker", "aruco", "--desired-from-frame",
                                         "-1", "--policy", "event"])
    assert code == 2 and "policy 'event' needs an xi model" in line
    code, line = _line(capsys, replay, [str(bag), "--tracker", "ideal",
                                         "--desired-from-frame", "-1"])
    assert line == (f"stibvs-replay: error: {bag}: --tracker ideal needs a plant that "
                    "measures the features (sim, kinematic); a bag has frames only: use "
                    "blobs, orb, aruco or apriltag")


def test_no_marker_names_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "m.bag", "ros1", "pinhole", frames=2)
    code, line = _line(capsys, replay, [str(bag), "--tracker", "aruco",
                                         "--desired-from-frame", "-1",
                                         "--marker-dict", "DICT_7X7_50"])
    assert code == 3
    assert line == (f"stibvs-replay: tracked nothing: {bag}: no marker on frame 1 of "
                    "/cam/image/compressed (stamped 1700000000100000000 ns) (dictionaries "
                    "tried: DICT_7X7_50); pass --marker-dict and --marker-id, or set [marker] "
                    "in the scenario or --topic-map")


def test_a_plant_without_frames_takes_the_ideal_tracker(recorded_log: Path) -> None:
    from replay.errors import ConfigError
    from replay.runs.log import replay_log

    res = replay_log(recorded_log, {}, plant="kinematic")
    assert res.result.tracked_steps > 0
    assert ("the kinematic plant has no frames: the ideal tracker (the plant's true features) "
            "runs instead of the scenario's blobs (--tracker to choose)") in res.notes
    with pytest.raises(ConfigError) as err:
        replay_log(recorded_log, {"run": {"tracker": "blobs"}}, plant="kinematic")
    assert str(err.value) == (f"{recorded_log}: --tracker blobs needs frames and the kinematic "
                              "plant has none: use --tracker ideal, or a plant with frames "
                              "(--plant log, synthetic or sim)")


def test_the_trace_of_an_orb_replay_audits(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_bag(tmp_path / "o.bag", "ros1", "pinhole", frames=6)
    trace = tmp_path / "t.mcap"
    code, _, _ = _json(capsys, replay, [str(bag), "--tracker", "orb", "--desired-from-frame",
                                         "-1", "-o", str(trace)])
    assert code == 0
    code, d, _ = _json(capsys, verify, ["audit", str(trace)])
    assert code in (0, 1) and d["error"] is None and str(trace) in d


def test_one_frame_and_an_empty_camera_info_topic_in_a_map(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from replay.config.topicmap import load_topic_map

    one = write_bag(tmp_path / "one.bag", "ros1", "pinhole", frames=1)
    code, line = _line(capsys, replay, [str(one), "--desired-from-frame", "1"])
    assert code == 2
    assert line == ("stibvs-replay: error: --desired-from-frame 1: the image topic has 1 "
                    "frame (0 to 0, or -1 to -1)")
    tm = tmp_path / "map.toml"
    tm.write_text('format = 1\nimage_topic = "/cam/image/compressed"\ncamera_info_topic = ""\n')
    assert load_topic_map(tm).no_camera_info
    tm2 = tmp_path / "map2.toml"
    tm2.write_text('format = 1\nimage_topic = "/cam/image/compressed"\n')
    assert not load_topic_map(tm2).no_camera_info


def test_record_into_a_missing_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sim_recorder.cli import main as record

    out = tmp_path / "nope" / "r.mcap"
    code, d, _ = _json(capsys, record, ["--scenario", "datasets/scenarios/paper.toml",
                                          "-o", str(out)])
    assert code == 2 and d["error"] == (f"-o {out}: the folder {out.parent} does not exist; "
                                        "create it first or pass a path in an existing folder")
