"""Targets given in the scenario, on data made here: the blob
tracker's polarity, the ``[marker]`` table (and ``stibvs-scenario from-bag`` writing it),
PnP on the four-marker layout, and ORB on a distorted camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario, scenario_from_text
from replay.config.topicmap import TopicFlags
from replay.engine.build import build_tracker
from replay.errors import ConfigError, NothingTracked
from replay.plants.bags import BagOptions, GoalOptions, setup_bag
from replay.plants.bags.synth import (
    CAMERAS,
    FOUR_CENTRE_M,
    FOUR_IDS,
    GOAL,
    Renderer,
    board,
    poses,
    true_centres,
    write_bag,
)
from replay.plants.synthetic import DESIRED, Style, render
from replay.se3 import pose_matrix
from replay.stack.camera import for_camera
from replay.stack.scene import build_scene
from replay.stack.tracking.blobs import BlobTracker
from replay.types import Observation

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "datasets" / "scenarios" / "paper.toml"
TEMPLATE = ROOT / "replay" / "config" / "scenario_template.toml"
FRAMES = 12


def test_blob_polarity_light_dots_on_a_dark_board() -> None:
    s = DESIRED + np.tile([0.37, -0.21], 4)  # off the pixel grid
    img = render(s, radius=14.0, style=Style(board=25.0, dot=230.0), seed=3)
    dark = BlobTracker(640, 480).track(Observation(0, 0, image=img), None)
    assert not dark.ok
    sc = load_scenario(PAPER).replace(run={"blob_polarity": "light"})
    light = build_tracker(sc)
    assert isinstance(light, BlobTracker) and light.polarity == "light"
    for pred in (None, s + 2.0):  # acquisition, then tracking near a prediction
        res = light.track(Observation(0, 0, image=img), pred)
        assert res.ok and np.abs(res.features - s).max() < 0.1


def test_polarity_and_marker_keys_validate_and_hash() -> None:
    paper = load_scenario(PAPER)
    assert paper.run.blob_polarity == "dark" and paper.marker.ids == ()
    assert paper.replace(run={"blob_polarity": "light"}).controller_hash() != \
        paper.controller_hash()
    with_marker = paper.replace(marker={"dictionary": "DICT_4X4_50", "ids": [7], "size_m": 0.1})
    assert with_marker.controller_hash() != paper.controller_hash()
    text = PAPER.read_text()
    again = scenario_from_text(text + '\n[marker]\ndictionary = "DICT_4X4_50"\nids = [7]\n'
                               "size_m = 0.1\n", "m.toml")
    assert again.marker == with_marker.marker
    with pytest.raises(ConfigError, match=r"m\.toml: key 'run\.blob_polarity' = 'grey'"):
        scenario_from_text(text.replace('tracker = "blobs"',
                                        'tracker = "blobs"\nblob_polarity = "grey"'), "m.toml")
    with pytest.raises(ConfigError, match=r"m\.toml: key 'marker\.ids' .*0, 1 or 4 ids"):
        scenario_from_text(text + "\n[marker]\nids = [1, 2]\n", "m.toml")


@pytest.fixture(scope="module")
def four(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("four") / "four", "ros2-mcap", "plumb_bob", "png",
                     True, FRAMES, layout="four")


@pytest.fixture(scope="module")
def one(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("one") / "one.bag", "ros1", "plumb_bob", "mono8",
                     True, FRAMES)


def _args(scenario: str | None = None, **topics: str) -> BagOptions:
    """The options of a bag replay with the goal from the last frame."""
    return BagOptions(scenario=scenario, topics=TopicFlags(**topics), goal=GoalOptions(frame=-1))


def _scenario_file(tmp_path: Path, marker: str, tracker: str = "aruco") -> Path:
    p = tmp_path / "with-marker.toml"
    p.write_text(TEMPLATE.read_text().replace('tracker = "aruco"', f'tracker = "{tracker}"')
                 + f"\n[marker]\n{marker}\n")
    return p


def test_four_marker_layout_gives_z_star_by_pnp(four: Path, tmp_path: Path) -> None:
    """The marker table in the scenario (no topic map): four ids, their side: s* are the
    centres, p* the plane of the markers' poses, so z* is each centre's true depth."""
    scen = _scenario_file(tmp_path, 'dictionary = "DICT_4X4_50"\nids = [1, 2, 3, 4]\n'
                                    "size_m = 0.1")
    st = setup_bag(four, _args(scenario=str(scen), image_topic="/cam/image/compressed"), {})
    assert "the plane of their centres" in st.notes[-1]
    c, t = FOUR_CENTRE_M, pose_matrix(GOAL)
    pts = np.array([[-c, -c, 0.0], [c, -c, 0.0], [-c, c, 0.0], [c, c, 0.0]])
    true_z = ((t[:3, :3] @ pts.T).T + t[:3, 3])[:, 2]
    assert np.abs(build_scene(st.scenario).z_star - true_z).max() < 0.002
    cam, lam = CAMERAS["plumb_bob"], st.scenario.camera.focal_px
    ideal = lam * cam.normalise(true_centres(cam, t))
    assert np.abs(np.asarray(st.scenario.target.desired_features) - ideal.reshape(-1)).max() < 1.0
    assert st.scenario.marker.ids == FOUR_IDS


def test_topic_map_marker_over_the_scenario_and_from_bag_writes_it(
        one: Path, tmp_path: Path) -> None:
    scen = _scenario_file(tmp_path, 'dictionary = "DICT_4X4_50"\nids = [3]')  # wrong id
    tm = tmp_path / "map.toml"
    tm.write_text('format = 1\nimage_topic = "/cam/image_raw"\n[marker]\nids = [7]\n'
                  "size_m = 0.1\n")
    st = setup_bag(one, _args(scenario=str(scen), topic_map=str(tm)), {})
    assert (st.marker.dictionary, st.marker.ids, st.marker.size_m) == ("DICT_4X4_50", (7,), 0.1)
    assert abs(st.scenario.target.desired_pose[2] - GOAL[2]) < 0.005  # PnP on marker 7
    from replay.cli.scenario import main as scenario

    out = tmp_path / "mine.toml"
    assert scenario(["from-bag", str(one), "--topic-map", str(tm), "-o", str(out)]) == 0
    written = load_scenario(out)  # no dictionary given: searched (4X4_50 is 4X4_1000's start)
    assert (written.marker.dictionary, written.marker.ids, written.marker.size_m) == \
        ("DICT_4X4_1000", (7,), 0.1)
    assert "[marker]" in out.read_text()
    with pytest.raises(NothingTracked, match=r"marker 3 .* not found"):
        setup_bag(one, _args(scenario=str(scen), image_topic="/cam/image_raw"), {})


def test_orb_on_a_distorted_camera(four: Path, tmp_path: Path) -> None:
    """ORB's reference features are s* (ideal) converted to where the distorted camera
    sees them on the reference image: on the reference frame the tracker returns s*, on
    the others the true (ideal) centres within ORB's accuracy; a bag replay converges."""
    cam = CAMERAS["plumb_bob"]
    sc, _ = for_camera(load_scenario(TEMPLATE).replace(run={"tracker": "orb"}), cam)
    lam, goal = sc.camera.focal_px, pose_matrix(GOAL)
    s_star = lam * cam.normalise(true_centres(cam, goal))
    sc = sc.replace(target={"desired_features": list(s_star.reshape(-1))})
    rend = Renderer(cam, board("four"))
    tracker = build_tracker(sc, rend.draw(goal), camera=cam)
    same = tracker.track(Observation(0, 0, image=rend.draw(goal)), None)
    assert same.ok and np.abs(same.features - s_star.reshape(-1)).max() < 1e-6
    errs = []
    for t_ct in poses(FRAMES)[:-4:2]:
        res = tracker.track(Observation(0, 0, image=rend.draw(t_ct)), None)
        truth = lam * cam.normalise(true_centres(cam, t_ct))
        assert res.ok
        errs.append(np.abs(res.features - truth.reshape(-1)).max())
    assert max(errs) < 2.5, errs
    from replay.cli.main import main

    scen = tmp_path / "orb.toml"
    scen.write_text(TEMPLATE.read_text().replace('tracker = "aruco"', 'tracker = "orb"'))
    assert main([str(four), "--scenario", str(scen), "--image-topic",
                 "/cam/image/compressed"]) == 2  # orb on a bag needs the goal frame
    assert main([str(four), "--tracker", "orb", "--desired-from-frame", "-1", "--image-topic",
                 "/cam/image/compressed"]) == 0
