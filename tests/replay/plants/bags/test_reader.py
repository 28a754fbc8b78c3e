"""Bags a reader could refuse, each opened or refused in one line: a bare
``.db3``, a folder that is not a bag, old type names and custom types, camera info that
does not fit the frames, truncated ROS 1 bags and a ROS 1 bag named ``.mcap``. Every bag is
written here with rosbags' writers (drawn frames, 160x120); faults are plain file edits."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import get_types_from_msg

from replay.cli.main import main
from replay.config.camera import pinhole
from replay.config.scenario import load_scenario, scaled
from replay.config.topicmap import TopicFlags
from replay.config.validate import dump_toml
from replay.errors import ConfigError, LogError, short_list
from replay.plants.bags import BagOptions
from replay.plants.bags.export import BagMessages
from replay.plants.bags.reader import normalise_type, open_reader
from replay.plants.synthetic import render
from replay.runs.bag import replay_bag

REPO = Path(__file__).resolve().parents[4]
T_IMAGE, T_INFO, T_STATUS = "/cam/image", "/cam/camera_info", "/robot/status"
STATUS = "my_robot_msgs/msg/Status"
STATUS_MSG = "std_msgs/Header header\nfloat64 battery\nstring mode\n"


@pytest.fixture(scope="module")
def scen(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sc = scaled(load_scenario(REPO / "datasets/scenarios/paper.toml"), 160)
    p = tmp_path_factory.mktemp("scen") / "scenario.toml"
    p.write_text(dump_toml(sc.replace(run={"steps": 25}).to_dict()), encoding="utf-8")
    return p


def _args(scen: Path, **kw: Any) -> BagOptions:
    topics: dict[str, Any] = {"image_topic": T_IMAGE}
    topics.update({k: kw.pop(k) for k in list(kw) if k.endswith("_topic")})
    return BagOptions(scenario=str(scen), topics=TopicFlags(**topics), **{"steps": 4, **kw})


def _frame() -> np.ndarray:
    return render(np.array([-30.0, -20, 30, -20, -30, 20, 30, 20]), radius=4.0, width=160,
                  height=120)


def _ros2(path: Path, info: tuple[int, int] | None = None, status: bool = False) -> Path:
    """A 6-frame ROS 2 sqlite3 bag folder (and camera info of size ``info``, a custom type)."""
    m = BagMessages(ros1=False)
    m.ts.register(get_types_from_msg(STATUS_MSG, STATUS))
    img = _frame()
    with Writer2(path, version=9) as w:
        c = w.add_connection(T_IMAGE, "sensor_msgs/msg/Image", typestore=m.ts)
        ci = w.add_connection(T_INFO, "sensor_msgs/msg/CameraInfo", typestore=m.ts) if info \
            else None
        cs = w.add_connection(T_STATUS, STATUS, typestore=m.ts) if status else None
        for i in range(6):
            t = (i + 1) * 100_000_000
            w.write(c, t, m.serialize(m.image(img, t)))
            if ci is not None and info is not None:
                w.write(ci, t, m.serialize(m.camera_info(pinhole(*info, 150.0, "test"), t)))
            if cs is not None:
                st = m.ts.types[STATUS](header=m.header(t, "base"), battery=0.5 + i, mode="auto")
                w.write(cs, t, m.serialize(st))
    return path


def _ros1(path: Path) -> Path:
    m = BagMessages(ros1=True)
    img = _frame()
    with Writer1(path) as w:
        c = w.add_connection(T_IMAGE, "sensor_msgs/msg/Image", typestore=m.ts)
        for i in range(6):
            t = (i + 1) * 100_000_000
            w.write(c, t, m.serialize(m.image(img, t)))
    return path


def test_bare_db3_opens(tmp_path: Path, scen: Path) -> None:
    bag = _ros2(tmp_path / "bag")
    (bag / "metadata.yaml").unlink()
    res = replay_bag(bag / "bag.db3", _args(scen), {})
    assert res.result.steps == 4 and res.plant == "log"
    with pytest.raises(LogError) as info:
        replay_bag(bag, _args(scen), {})
    assert str(info.value) == (f"{bag}: a folder, but not a ROS 2 bag (no metadata.yaml): "
                               "pass the storage file (bag.db3)")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(LogError) as info:
        replay_bag(empty, _args(scen), {})
    assert str(info.value) == f"{empty}: a folder, but not a ROS 2 bag (no metadata.yaml)"


def test_old_type_names_and_custom_types(tmp_path: Path, scen: Path) -> None:
    """An old release's names (no ``/msg/``, no hashes) and no definition of the standard
    types; the custom type keeps its own definition in the bag."""
    bag = _ros2(tmp_path / "old", status=True)
    con = sqlite3.connect(bag / "old.db3")
    con.execute("UPDATE topics SET type = replace(type, '/msg/', '/'), type_description_hash = ''")
    con.execute("DELETE FROM message_definitions WHERE topic_type NOT LIKE 'my_robot_msgs/%'")
    con.execute("UPDATE message_definitions SET topic_type = replace(topic_type, '/msg/', '/'), "
                "type_description_hash = ''")
    con.commit()
    con.close()
    meta = bag / "metadata.yaml"
    text = re.sub(r"\n\s*type_description_hash:\s*RIHS01_\w+", "", meta.read_text())
    meta.write_text(text.replace("/msg/", "/"))
    reader = open_reader(bag)
    try:
        assert {c.msgtype for c in reader.connections} == {"sensor_msgs/Image",
                                                           "my_robot_msgs/Status"}
        conn = next(c for c in reader.connections if c.topic == T_STATUS)
        raw = next(r for c, _, r in reader.messages(connections=[conn]))
        st = reader.deserialize(raw, normalise_type(conn.msgtype))
        assert (st.battery, st.mode) == (0.5, "auto")
    finally:
        reader.close()
    res = replay_bag(bag, _args(scen, image_topic=None), {})  # the only image topic, found
    assert res.result.steps == 4
    assert res.result.events.get("bad_image") is None


def test_camera_info_size_is_not_the_frames(tmp_path: Path, scen: Path) -> None:
    bag = _ros2(tmp_path / "info", info=(320, 240))
    with pytest.raises(ConfigError) as info:
        replay_bag(bag, _args(scen, camera_info_topic=T_INFO), {})
    assert str(info.value) == (
        f"{bag}: camera info on {T_INFO} is 320x240 px but the frames on {T_IMAGE} are "
        f"160x120 px; pass --camera-info-topic with the camera info of {T_IMAGE}, or an "
        "[intrinsics] table in --topic-map")


def test_truncated_ros1_bag(tmp_path: Path, scen: Path) -> None:
    data = _ros1(tmp_path / "run.bag").read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError) as info:
        replay_bag(cut, _args(scen), {})
    msg = str(info.value)
    assert msg.startswith(f"{cut}: a truncated ROS 1 bag (its index at byte ")
    assert msg.endswith(f"is past the end, {len(data) // 2} bytes); run `rosbag reindex "
                        "cut.bag` and replay the reindexed bag")
    inside = tmp_path / "inside.bag"
    inside.write_bytes(data[:-40])  # cut inside the index
    with pytest.raises(LogError, match=r"inside\.bag: a ROS 1 bag whose index at byte \d+ is "
                       r"cut off or damaged; run `rosbag reindex inside\.bag`"):
        replay_bag(inside, _args(scen), {})


def test_ros1_bag_named_mcap(tmp_path: Path, scen: Path, capsys: pytest.CaptureFixture[str]
                             ) -> None:
    p = tmp_path / "robot.mcap"
    p.write_bytes(_ros1(tmp_path / "robot.bag").read_bytes())
    want = f"{p}: a ROS 1 bag (#ROSBAG V2.0) named *.mcap: rename it to *.bag"
    with pytest.raises(LogError) as info:
        replay_bag(p, _args(scen), {})
    assert str(info.value) == want
    assert main([str(p), "--scenario", str(scen)]) == 2
    assert capsys.readouterr().err.strip() == f"stibvs-replay: error: {want}"


def test_expect_reproduce_on_a_bag(tmp_path: Path, scen: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    bag = _ros2(tmp_path / "bag")
    assert main([str(bag), "--scenario", str(scen), "--expect-reproduce"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"stibvs-replay: error: {bag}: --expect-reproduce: a real robot's bag carries no "
        "recorded decisions to reproduce")


def test_long_topic_lists_are_cut(tmp_path: Path, scen: Path) -> None:
    m = BagMessages(ros1=False)
    bag = tmp_path / "many"
    with Writer2(bag, version=9) as w:
        for i in range(90):
            c = w.add_connection(f"/t{i:02d}", "geometry_msgs/msg/Twist", typestore=m.ts)
            w.write(c, 1, m.serialize(m.twist(np.zeros(6), 1).twist))
    with pytest.raises(LogError) as info:
        replay_bag(bag, _args(scen, image_topic="/nope"), {})
    msg = str(info.value)
    assert msg.endswith("/t19 (geometry_msgs/msg/Twist) and 70 more (90 in all)")
    assert "/t20" not in msg and "\n" not in msg
    assert short_list(["a", "b"]) == "a, b"
