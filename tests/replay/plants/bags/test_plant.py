"""Real robot bags: our logs exported to ROS 1 / ROS 2 bags replay exactly like the MCAP,
and every fault of a bag or a topic map is a one-line LogError / ConfigError."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import Writer as Writer2

from replay.config.camera import pinhole
from replay.config.scenario import Scenario, load_scenario, scaled, scenario_from_text
from replay.config.topicmap import TopicFlags, load_topic_map, topic_map_from_flags
from replay.config.validate import dump_toml
from replay.engine.engine import HistorySink
from replay.errors import ConfigError, LogError
from replay.log import open_log
from replay.plants.bags import BagOptions
from replay.plants.bags.export import T_IMAGE, BagMessages, export_bag
from replay.plants.bags.reader import decode_frame
from replay.plants.synthetic import render
from replay.runs.bag import replay_bag
from replay.runs.log import replay_log
from replay.types import EventKind, StepRecord
from sim_recorder.record import record

REPO = Path(__file__).resolve().parents[4]


def _scenario() -> Scenario:
    """The paper scenario at 160 px with the paper's box: a bag carries no joint-rate map,
    which the Jacobian input set's rows need, so only a box replays as recorded."""
    sc = scaled(load_scenario(REPO / "datasets/scenarios/paper.toml"), 160)
    return sc.replace(run={"steps": 25}, mpc={"input_set": "box"})


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 25-step PyBullet recording of the paper scenario at 160 x 120 px (made once), with
    PNG frames (CompressedImage, as many real bags have)."""
    out = tmp_path_factory.mktemp("rec") / "run.mcap"
    record(_scenario(), out, image_format="png")
    return out


@pytest.fixture(scope="module")
def scen(rec: Path) -> Path:
    """The scenario embedded in the recording, as a file."""
    p = rec.with_suffix(".toml")
    p.write_text(open_log(rec).scenario_text or "", encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def scen0(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test scenario as a file (for the tests that need no recording)."""
    p = tmp_path_factory.mktemp("scen") / "scenario.toml"
    p.write_text(dump_toml(_scenario().to_dict()), encoding="utf-8")
    return p


def _args(scenario: Path | None, topic_map: Path | None = None, **kw: Any) -> BagOptions:
    """The options of a bag replay; topic keywords (``image_topic``, ...) go to the flags."""
    topics = {k: kw.pop(k) for k in list(kw) if k.endswith("_topic")}
    return BagOptions(scenario=str(scenario) if scenario else None,
                      topics=TopicFlags(topic_map=str(topic_map) if topic_map else None,
                                        **topics), **kw)


def _bag(rec: Path, kind: str, name: str, **kw: Any) -> tuple[Path, Path]:
    out = rec.parent / (f"{name}.bag" if kind == "ros1" else name)
    if not out.exists():
        export_bag(rec, out, kind, **kw)  # type: ignore[arg-type]
    return out, Path(f"{out}.topics.toml")


def _triggers(recs: list[StepRecord]) -> list[tuple[int, int | None]]:
    return [(r.k, r.decision.d if r.decision else None) for r in recs if r.triggered]


@pytest.fixture(scope="module")
def ref(rec: Path) -> list[StepRecord]:
    """The MCAP replayed with the log plant and the recorded configuration."""
    h = HistorySink()
    res = replay_log(rec, {}, plant="log", sinks=(h,))
    assert res.reproduced is True and res.result.steps == 25
    assert any(r.track is not None and r.track.ok for r in h.records)  # a meaningful run
    return h.records


@pytest.mark.parametrize("kind", ["ros1", "ros2"])
def test_bag_replays_like_the_mcap(rec: Path, scen: Path, ref: list[StepRecord], kind: str) -> None:
    bag, tm = _bag(rec, kind, f"run_{kind}")
    h = HistorySink()
    res = replay_bag(bag, _args(scen, tm), {}, sinks=(h,))
    assert (res.plant, res.recorded_policy, res.reproduced) == ("log", "unknown (real robot)", None)
    assert any("shadow replay" in n for n in res.notes)
    assert res.result.steps == 25
    assert _triggers(h.records) == _triggers(ref)
    for a, b in zip(ref, h.records, strict=True):
        assert (a.track is None) == (b.track is None)
        if a.track is not None and b.track is not None:
            assert a.track.status == b.track.status
            np.testing.assert_allclose(b.track.features, a.track.features, atol=1e-6)
        np.testing.assert_allclose(b.command, a.command, atol=1e-9)


def test_bare_ros2_mcap_with_compressed_frames(rec: Path, scen: Path,
                                               ref: list[StepRecord]) -> None:
    """Our own MCAP read as a foreign ros2 .mcap: PNG CompressedImage frames, 8 steps."""
    args = _args(scen, image_topic="/camera/image/compressed",
                 camera_info_topic="/camera/camera_info", twist_topic="/cmd/twist", steps=8)
    h = HistorySink()
    res = replay_bag(rec, args, {}, sinks=(h,))
    assert res.result.steps == 8 and not res.result.events.get("missing_frame")
    assert _triggers(h.records) == _triggers(ref[:8])
    for a, b in zip(ref[:8], h.records, strict=True):
        if a.track is not None and b.track is not None:
            np.testing.assert_allclose(b.track.features, a.track.features, atol=1e-6)


def test_recorded_command_and_cli(rec: Path, scen: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    from replay.cli.main import main
    from replay.plants.bags import BagPlant

    bag, tm = _bag(rec, "ros2", "run_ros2")
    log = [s.record.command for s in open_log(rec).iter_steps()]
    cam = pinhole(160, 120, 150.0)
    plant = BagPlant(bag, load_topic_map(tm), 0.1, cam, "/camera/image")
    try:
        for k in (0, 3, 24):
            plant.observe(k, need_image=False)
            np.testing.assert_allclose(np.asarray(plant.recorded_command(k)), log[k])
    finally:
        plant.close()
    assert main([str(bag), "--scenario", str(scen), "--topic-map", str(tm), "--steps", "4",
                 "--json"]) == 0
    assert '"recorded_policy": "unknown (real robot)"' in capsys.readouterr().out


def test_missing_image_topic_lists_topics(rec: Path, scen: Path) -> None:
    bag, tm = _bag(rec, "ros1", "run_ros1")
    with pytest.raises(LogError, match=r"no topic /nope .*/camera/image \(sensor_msgs/msg/Image\)"):
        replay_bag(bag, _args(scen, tm, image_topic="/nope"), {})


def test_dropped_frames_are_events(rec: Path, scen: Path) -> None:
    bag, tm = _bag(rec, "ros2", "run_drop3", drop_every=3, storage="mcap")
    h = HistorySink()
    res = replay_bag(bag, _args(scen, tm, steps=12), {}, sinks=(h,))
    assert res.result.steps == 12
    assert res.result.events.get("missing_frame") == 4  # k = 2, 5, 8, 11
    for r in h.records:
        missing = any(e.kind is EventKind.MISSING_FRAME for e in r.events)
        assert missing == (r.k % 3 == 2)
        if missing and r.triggered:
            assert r.track is not None and r.track.status == "bad_image"


def test_out_of_order_stamps(tmp_path: Path, scen0: Path) -> None:
    msgs = BagMessages(ros1=False)
    img = render(np.array([-30.0, -20, 30, -20, -30, 20, 30, 20]), radius=4.0, width=160,
                 height=120)
    out = tmp_path / "ooo"
    with Writer2(out, version=9) as w:
        conn = w.add_connection(T_IMAGE, "sensor_msgs/msg/Image", typestore=msgs.ts)
        for i, ms in enumerate((0, 100, 50, 200, 300)):
            w.write(conn, i, msgs.serialize(msgs.image(img, ms * 1_000_000)))
    h = HistorySink()
    res = replay_bag(out, _args(scen0, image_topic=T_IMAGE), {}, sinks=(h,))
    assert res.result.steps == 4
    late = [r.k for r in h.records if any(e.kind is EventKind.TIMESTAMP_ORDER for e in r.events)]
    assert late == [1]
    assert any("the scenario's camera 160x120 px, focal 150 px is assumed" in n for n in res.notes)


@pytest.mark.parametrize("name", ["junk.bag", "junk.mcap", "junkdir"])
def test_garbage_is_a_log_error(tmp_path: Path, scen0: Path, name: str) -> None:
    p = tmp_path / name
    if name == "junkdir":
        p.mkdir()
        (p / "x.db3").write_bytes(b"garbage" * 10)
    else:
        p.write_bytes(b"\x00garbage\xff" * 100)
    with pytest.raises(LogError, match=str(p)):
        replay_bag(p, _args(scen0, image_topic="/camera/image"), {})


def test_bag_needs_scenario(rec: Path) -> None:
    bag, tm = _bag(rec, "ros1", "run_ros1")
    with pytest.raises(ConfigError, match="needs --scenario, or --desired-from-frame"):
        replay_bag(bag, _args(None, tm), {})


def test_camera_info_maps_the_scenario(rec: Path, scen: Path, tmp_path: Path) -> None:
    """A scenario whose camera differs from the bag's camera info is mapped to the bag's
    camera by the stated rule (printed once), not refused."""
    bag, tm = _bag(rec, "ros2", "run_ros2")
    sc = scenario_from_text(scen.read_text(), "x")
    other = tmp_path / "other.toml"
    other.write_text(dump_toml(sc.replace(camera={"focal_px": sc.camera.focal_px + 1.5}).to_dict()))
    res = replay_bag(bag, _args(other, tm, steps=3), {})
    rule = [n for n in res.notes if "scaled by f = 150 / 151.5" in n]
    assert len(rule) == 1 and "camera info on /camera/camera_info" in rule[0]


@pytest.mark.parametrize(("text", "match"), [
    ('format = 1\nimage_topic = "/a"\nextra = 1\n', "unknown key 'extra'"),
    ('format = 1\ntwist_topic = "/a"\n', "missing key 'image_topic'"),
    ('format = 1\nimage_topic = 3\n', "key 'image_topic' must be a string"),
    ('format = 2\nimage_topic = "/a"\n', "key 'format'"),
    ('format = 1\nimage_topic = "/a"\ndt = "x"\n', "key 'dt' must be a number"),
    ('format = 1\nimage_topic = "/a"\n[intrinsics]\nwidth = 160\n', "'intrinsics.height'"),
])
def test_topic_map_validation(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "map.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=f"{p}: .*{match}"):
        load_topic_map(p)


def test_flags_override_the_map(tmp_path: Path) -> None:
    p = tmp_path / "map.toml"
    p.write_text('format = 1\nimage_topic = "/a"\ntwist_topic = "/t"\ndt = 0.05\n'
                 '[intrinsics]\nwidth = 160\nheight = 120\nfocal_px = 150.0\n')
    tm = topic_map_from_flags(TopicFlags(str(p), image_topic="/b", camera_info_topic="/i"))
    assert (tm.image_topic, tm.camera_info_topic, tm.twist_topic, tm.dt) == ("/b", "/i", "/t", 0.05)
    assert tm.intrinsics is not None and (tm.intrinsics.fx, tm.intrinsics.fy) == (150.0, 150.0)


def _image_msg(a: np.ndarray, enc: str, big: bool = False, pad: int = 0) -> Any:
    msgs = BagMessages(ros1=False)
    h, w = a.shape[:2]
    row = a.reshape(h, -1).view(np.uint8)
    data = np.pad(row, ((0, 0), (0, pad))).reshape(-1)
    return msgs.t["sensor_msgs/msg/Image"](header=msgs.header(1, ""), height=h, width=w,
                                           encoding=enc, is_bigendian=int(big),
                                           step=row.shape[1] + pad, data=data)


def _dec(msg: Any) -> np.ndarray:
    out, _ = decode_frame(msg)
    return np.zeros(0, np.uint8) if out is None else out


def test_decode_encodings() -> None:
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (6, 5, 3), dtype=np.uint8)
    assert np.array_equal(_dec(_image_msg(bgr, "bgr8", pad=3)), bgr)
    assert np.array_equal(_dec(_image_msg(bgr[:, :, ::-1].copy(), "rgb8")), bgr)
    bgra = np.dstack([bgr, np.full((6, 5), 7, np.uint8)])
    assert np.array_equal(_dec(_image_msg(bgra, "bgra8")), bgr)
    rgba = np.dstack([bgr[:, :, ::-1], np.full((6, 5), 7, np.uint8)])
    assert np.array_equal(_dec(_image_msg(rgba, "rgba8")), bgr)
    m16 = rng.integers(0, 65536, (6, 5), dtype=np.uint16)
    assert np.array_equal(_dec(_image_msg(m16.astype(">u2"), "mono16", big=True)),
                          (m16 >> 8).astype(np.uint8))
    assert decode_frame(_image_msg(bgr, "bayer_rggb8"))[0] is None
    msgs = BagMessages(ros1=False)
    png = msgs.t["sensor_msgs/msg/CompressedImage"](
        header=msgs.header(1, ""), format="png",
        data=np.frombuffer(cv2.imencode(".png", bgr)[1].tobytes(), np.uint8))
    assert np.array_equal(_dec(png), bgr)


def test_a_bag_says_the_ocp_has_no_joint_rate_map(rec: Path, scen: Path) -> None:
    bag, tm = _bag(rec, "ros2", "run_jacobian")
    limits = [0.8, 0.8, 1.0] + [1.5707963267948966] * 5
    res = replay_bag(bag, _args(scen, tm),
                     {"mpc": {"input_set": "realisable", "joint_rate_limits": limits}})
    assert any("no kinematic model of the robot" in n for n in res.notes), res.notes
