"""Real robot logs on data made here: ArUco marker bags drawn through real camera models
(1280x720 plumb_bob, 848x800 fisheye), JPEG and raw frames, camera info present and
absent, written with rosbags' ROS 1 and ROS 2 (sqlite3, mcap) writers."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from replay.cli.main import main
from replay.config.camera import camera_model
from replay.config.topicmap import TopicFlags
from replay.errors import ConfigError
from replay.plants.bags.reader import info_topics
from replay.plants.bags.synth import CAMERAS, GOAL, Renderer, board, poses, true_corners, write_bag
from replay.stack.camera import CameraTracker
from replay.stack.tracking.aruco import CORNER_ORDER, ArucoTracker
from replay.types import Observation

FRAMES = 20


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    return {
        "ros1": write_bag(d / "pb.bag", "ros1", "plumb_bob", "bgr8", True, FRAMES),
        "sqlite": write_bag(d / "fish", "ros2-sqlite3", "fisheye", "mono8", True, FRAMES),
        "noinfo": write_bag(d / "noinfo", "ros2-mcap", "plumb_bob", "jpeg", False, FRAMES),
    }


@pytest.mark.parametrize(("camera", "tol"), [("plumb_bob", 0.3), ("fisheye", 0.4)])
def test_aruco_corners_within_0_3_px(camera: str, tol: float) -> None:
    """Within 0.3 px on the 1280x720 camera; the fisheye's smaller markers (45-60 px wide,
    strongly distorted) reach 0.35 px (measured), so 0.4 there."""
    cam = CAMERAS[camera]
    rend = Renderer(cam, board())
    tracker = ArucoTracker(cam.width, cam.height, "DICT_4X4_50", (7,))
    centre = np.array([(cam.width - 1) / 2, (cam.height - 1) / 2])
    for t_ct in poses(12)[::2]:
        jpeg = cv2.imencode(".jpg", rend.draw(t_ct), [cv2.IMWRITE_JPEG_QUALITY, 92])[1]
        res = tracker.track(Observation(0, 0, image=cv2.imdecode(jpeg, 0)), None)
        assert res.ok
        truth = true_corners(cam, t_ct)[list(CORNER_ORDER)] - centre
        assert np.abs(res.features.reshape(4, 2) - truth).max() < tol


@pytest.mark.parametrize("camera", ["plumb_bob", "fisheye"])
def test_undistortion_against_opencv_projection(camera: str) -> None:
    cam = CAMERAS[camera]
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-0.5, 0.5, (50, 2)), rng.uniform(0.8, 2.0, 50)])
    k, d = np.asarray(cam.k).reshape(3, 3), np.asarray(cam.dist)
    if cam.model == "equidistant":
        px, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k, d)
    else:
        px, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, d)
    xn = cam.normalise(px.reshape(-1, 2))
    np.testing.assert_allclose(xn, pts[:, :2] / pts[:, 2:], atol=1e-9)
    # the tracker's pixels become lam * (x/z, y/z): the ideal image of focal lam
    inner = ArucoTracker(cam.width, cam.height, "DICT_4X4_50", (7,))
    ct = CameraTracker(inner, cam, 600.0)
    s = ct.to_ideal(px.reshape(-1) - np.tile([(cam.width - 1) / 2, (cam.height - 1) / 2], 50))
    np.testing.assert_allclose(s, 600.0 * (pts[:, :2] / pts[:, 2:]).reshape(-1), atol=1e-6)
    np.testing.assert_allclose(ct.to_real(s), ct.to_real(ct.to_ideal(ct.to_real(s))), atol=1e-6)


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict[str, object]]:
    rc = main([*argv, "--json"])
    return rc, json.loads(capsys.readouterr().out)


@pytest.mark.parametrize(("name", "topic"), [("ros1", "/cam/image_raw"),
                                             ("sqlite", "/cam/image_raw")])
def test_replay_reaches_the_goal_of_the_last_frame(bags: dict[str, Path], name: str, topic: str,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    rc, d = _json(capsys, [str(bags[name]), "--tracker", "aruco", "--desired-from-frame", "-1",
                           "--image-topic", topic, "-o", str(bags[name]) + ".trace.mcap"])
    assert rc == 0
    assert d["steps"] == FRAMES and d["tracked_steps"] == d["vta_calls"] and d["mpc_solves"]
    assert d["final_error_px_truth"] is None and isinstance(d["final_error_px_tracked"], float)
    assert d["final_error_px_tracked"] < 1.0
    assert d["decoded"] == d["vta_calls"] and d["decode_failures"] == 0
    notes = " ".join(d["notes"])  # type: ignore[arg-type]
    assert "camera info on /cam/camera_info" in notes and "marker from frame 19" in notes
    from verify.cli import main as verify

    assert verify(["audit", str(bags[name]) + ".trace.mcap"]) in (0, 1)


def test_first_step_is_far_from_the_goal(bags: dict[str, Path]) -> None:
    """The final error above is a real convergence: the first frame is far from s*."""
    from replay.engine.engine import HistorySink
    from replay.plants.bags import BagOptions, GoalOptions
    from replay.runs.bag import replay_bag

    h = HistorySink()
    args = BagOptions(topics=TopicFlags(image_topic="/cam/image_raw"), goal=GoalOptions(frame=-1))
    res = replay_bag(bags["ros1"], args, {"run": {"tracker": "aruco"}}, sinks=(h,))
    tracks = [r.track for r in h.records if r.track is not None]
    s_star = np.asarray(tracks[-1].features)  # the goal frame is the last one
    first = h.records[0].track
    assert first is not None and first.ok
    assert float(np.sqrt(np.mean((first.features - s_star) ** 2))) > 50.0
    assert res.result.tracked_steps == res.result.vta_calls


def test_no_camera_info_and_other_frames_is_one_line(
        bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """No camera info: the template's 640x480 camera does not fit the 1280x720 frames: one
    line naming the file, both sizes, that no camera_info was found, and the fixes."""
    bag = str(bags["noinfo"])
    assert main([bag, "--tracker", "aruco", "--desired-from-frame", "-1",
                 "--image-topic", "/cam/image/compressed"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"stibvs-replay: error: {bag}: no camera_info "
                                               "found (")
    assert "are 1280x720 px while the scenario's camera is 640x480 px; pass " \
        "--camera-info-topic" in err[0]
    scen = tmp_path / "s.toml"
    scen.write_text(Path("replay/config/scenario_template.toml").read_text())
    rc, d = _json(capsys, [bag, "--scenario", str(scen), "--image-topic", "/cam/image/compressed"])
    assert rc == 2 and "1280x720" in str(d["error"]) and d["frames"] == FRAMES


def test_marker_size_gives_z_star_by_pnp(bags: dict[str, Path], tmp_path: Path) -> None:
    from replay.plants.bags import BagOptions, GoalOptions, setup_bag

    tm = tmp_path / "map.toml"
    tm.write_text('format = 1\nimage_topic = "/cam/image_raw"\n'
                  '[marker]\ndictionary = "DICT_4X4_50"\nids = [7]\nsize_m = 0.1\n')
    args = BagOptions(topics=TopicFlags(topic_map=str(tm)), goal=GoalOptions(time=-0.05))
    st = setup_bag(bags["ros1"], args, {})
    assert abs(st.scenario.target.desired_pose[2] - GOAL[2]) < 0.005


def test_camera_model_faults_and_sibling_topics() -> None:
    assert info_topics("/cam/image/compressed") == ["/cam/image/camera_info", "/cam/camera_info",
                                                    "/camera_info"]
    with pytest.raises(ConfigError, match="x: distortion model 'weird'"):
        camera_model(640, 480, [1, 0, 0, 0, 1, 0, 0, 0, 1], "weird", [], "x")
    with pytest.raises(ConfigError, match="not calibrated"):
        camera_model(640, 480, [0.0] * 9, "plumb_bob", [0.0] * 5, "x")


def test_scenario_from_bag(bags: dict[str, Path], tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    from replay.cli.scenario import main as scenario
    from replay.config.scenario import load_scenario

    out = tmp_path / "mine.toml"
    assert scenario(["from-bag", str(bags["ros1"]), "--image-topic", "/cam/image_raw",
                     "-o", str(out)]) == 0
    sc = load_scenario(out)
    assert (sc.camera.width, sc.camera.height, sc.mpc.dt) == (1280, 720, 0.1)
    assert scenario(["from-bag", str(bags["ros1"]), "-o", str(out)]) == 2  # no --force
    capsys.readouterr()
    rc, d = _json(capsys, [str(bags["ros1"]), "--scenario", str(out)])
    assert rc == 0 and d["tracked_steps"] == FRAMES and d["final_error_px_tracked"] < 1.0  # type: ignore[operator]
