"""``stibvs-record`` end to end: the log read back by the mcap library and by rosbags (no
project code), the CLI's refusals and JSON, Ctrl-C and SIGKILL mid-run, determinism, and
every committed scenario."""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from replay.config.scenario import Scenario, load_scenario, scaled
from replay.config.validate import dump_toml
from replay.log import open_log
from replay.log import schema as s
from replay.runs.log import replay_log
from sim_recorder.cli import main
from sim_recorder.record import RecordResult, record
from sim_recorder.urdf import urdf_text
from verify.load import load_history

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "datasets" / "scenarios" / "paper.toml"
SCENARIOS = sorted((ROOT / "datasets" / "scenarios").glob("*.toml"))
STEPS = 30
#: topics published once per frame (the recorder logs every frame, raw mono8 by default)
PER_STEP = (s.T_IMAGE_RAW, s.T_CAMERA_INFO, s.T_CAMERA_POSE, s.T_TARGET_POSE, s.T_JOINTS,
            s.T_CMD, s.T_ACHIEVED, s.T_STEP)
#: topics published once per trigger (the VTA + MPC ran)
PER_TRIGGER = (s.T_FEATURES, s.T_PLAN, s.T_TRIGGER, s.T_COMPUTE)
#: every channel of a log of the paper scenario with raw frames (the default); certificate:
#: certified and event runs only; monitor: event runs only; actuation: runs with
#: ``trigger.actuation = "plant"`` only (the paper scenario's); the actuation map: runs with
#: ``mpc.actuation = "plant"`` only; the joint-rate map: ``mpc.joint_rate_limits`` only
#: (the paper scenario's)
CHANNELS = frozenset(s.TOPICS) - {s.T_IMAGE_PNG, s.T_CERTIFICATE, s.T_MONITOR,
                                  s.T_ACTUATION_MAP}


def channels(sc: Scenario) -> frozenset[str]:
    """The channels of a recording of ``sc`` with raw frames and a non-tube policy (the
    OCP's actuation map: ``mpc.actuation = "plant"`` only)."""
    out = CHANNELS
    if sc.trigger.actuation != "plant":
        out -= {s.T_ACTUATION, s.T_ACTUATION_REST}
    out -= frozenset() if sc.mpc.joint_rate_rows else {s.T_ACTUATION_RATES}
    return out | {s.T_ACTUATION_MAP} if sc.mpc.actuation == "plant" else out
#: wall-clock fields, the only part of a log that may differ between two runs
TIMING_FIELDS = frozenset({"ms", "cpu_ms", "solve_ms", "encode_ms", "decode_ms", "vta_ms",
                           "vta_cpu_ms", "mpc_ms", "mpc_cpu_ms"})
TIMED_TYPES = frozenset({s.COMPUTE, s.PLAN, s.FEATURES, s.STEP})
#: pixel noise on (the committed scenarios may have it off): the frames then depend on the
#: seed, and noisy PNGs (~110 kB at 320x240) fill the 1 MiB chunks in ~10 frames
NOISY: dict[str, object] = {"image_sigma": 2.0}


def small(steps: int = STEPS, **sections: dict[str, object]) -> Scenario:
    """The paper scenario at 320x240, ``steps`` steps, the self-triggered policy."""
    sc = scaled(load_scenario(PAPER), 320)
    run: dict[str, object] = {"steps": steps, **sections.pop("run", {})}
    return sc.replace(run=run, trigger={"policy": "self"}, **sections)


@dataclass(frozen=True)
class Recorded:
    path: Path
    rr: RecordResult


@pytest.fixture(scope="module")
def rec(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    out = tmp_path_factory.mktemp("rec") / "paper-320.mcap"
    rr = record(small(noise=NOISY), out)
    return Recorded(out, rr)


# ------------------------------------------------------------------ helpers
def mcap_messages(path: Path) -> Iterator[tuple[str, str, Any]]:
    """(topic, schema name, decoded message) for every message, with mcap + mcap_ros2."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert schema is not None
            yield channel.topic, schema.name, msg


def standard_typestore() -> Any:
    """A fresh ROS 2 Humble typestore without the project's types."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    assert s.STEP not in ts.fielddefs and s.COMPUTE not in ts.fielddefs
    return ts


def anyreader_counts(path: Path) -> tuple[set[str], Counter[str], list[tuple[str, Any]]]:
    """Channels, per-topic counts and the decoded step messages, read with rosbags only."""
    counts: Counter[str] = Counter()
    steps: list[tuple[str, Any]] = []
    with AnyReader([path], default_typestore=standard_typestore()) as reader:
        topics = {c.topic for c in reader.connections}
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)  # decoded from the embedded schema
            counts[conn.topic] += 1
            if conn.topic == s.T_STEP:
                steps.append((conn.msgtype, msg))
    return topics, counts, steps


def check_counts(counts: Counter[str], steps: int, triggered: set[int], per_trigger_k: dict[
        str, list[int]] | None = None) -> None:
    for topic in PER_STEP:
        assert counts[topic] == steps, topic
    for topic in PER_TRIGGER:
        assert counts[topic] == len(triggered), topic
    assert counts[s.T_ACTUATION] in (0, len(triggered))  # with the plan, where there is one
    assert counts[s.T_ACTUATION_REST] == 0  # V = 0 is asked for by the tube policies only
    if per_trigger_k is not None:
        for topic in PER_TRIGGER:
            assert sorted(per_trigger_k[topic]) == sorted(triggered), topic


def canonical(obj: Any, timed: bool) -> Any:
    """A hashable, order-preserving form of a decoded rosbags message (timings dropped)."""
    if isinstance(obj, np.ndarray):
        return (str(obj.dtype), obj.shape, obj.tobytes())
    if isinstance(obj, list | tuple):
        return tuple(canonical(x, timed) for x in obj)
    fields = getattr(obj, "__dataclass_fields__", None)
    if fields is None:
        return obj
    return tuple((name, canonical(getattr(obj, name), timed)) for name in fields
                 if not (timed and name in TIMING_FIELDS))


def payload_hash(path: Path) -> tuple[str, int]:
    """sha256 over every message but its wall-clock fields, and the number hashed."""
    h = hashlib.sha256()
    ts = s.typestore()
    n = 0
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            msgtype = s.TOPICS[channel.topic]
            msg = ts.deserialize_cdr(message.data, msgtype)
            h.update(channel.topic.encode())
            h.update(repr(canonical(msg, msgtype in TIMED_TYPES)).encode())
            n += 1
    return h.hexdigest(), n


def cli(*args: str | Path) -> list[str]:
    return [str(a) for a in args]


# ------------------------------------------------------- the log, read back
def test_mcap_library_reads_every_message(rec: Recorded) -> None:
    counts: Counter[str] = Counter()
    ks: dict[str, list[int]] = {t: [] for t in PER_TRIGGER}
    triggered: set[int] = set()
    step_ks = []
    for topic, schema, msg in mcap_messages(rec.path):
        counts[topic] += 1
        assert s.TOPICS[topic] == schema
        if topic in PER_TRIGGER:
            ks[topic].append(int(msg.k))
        if topic == s.T_STEP:
            step_ks.append(int(msg.k))
            if msg.triggered:
                triggered.add(int(msg.k))
        if topic == s.T_IMAGE_RAW:  # a sensor_msgs/Image any viewer shows
            assert msg.encoding == "mono8" and msg.step == msg.width
            assert len(msg.data) == msg.width * msg.height
    assert step_ks == list(range(STEPS))
    assert 0 in triggered and len(triggered) == rec.rr.result.vta_calls
    assert len(triggered) == rec.rr.result.mpc_solves
    check_counts(counts, STEPS, triggered, ks)
    with open(rec.path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert {c.topic for c in summary.channels.values()} == CHANNELS
        by_topic = {summary.channels[cid].topic: n
                    for cid, n in summary.statistics.channel_message_counts.items()}
        assert {t: n for t, n in by_topic.items() if n} == dict(counts)
        assert reader.get_header().profile == "ros2"


def test_rosbags_reads_every_message_from_embedded_schemas(rec: Recorded) -> None:
    topics, counts, steps = anyreader_counts(rec.path)
    assert topics == CHANNELS
    assert len(steps) == STEPS
    assert steps[0][0] == s.STEP
    triggered = {int(m.k) for _, m in steps if m.triggered}
    check_counts(counts, STEPS, triggered)
    assert sum(counts.values()) == sum(n for _, n in open_log(rec.path).topics.values())


def test_metadata_and_attachments(rec: Recorded) -> None:
    with open(rec.path, "rb") as f:
        reader = make_reader(f)
        metas = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name: a.data for a in reader.iter_attachments()}
    meta = metas[s.METADATA_NAME]
    assert meta["scenario"] == "paper"
    assert meta["seed"] == "2016" and meta["policy"] == "self"
    sc_meta = tomllib.loads(meta["scenario_toml"])
    assert sc_meta["camera"]["width"] == 320 and sc_meta["run"]["steps"] == STEPS
    versions = json.loads(meta["versions"])
    for pkg in ("numpy", "mcap", "rosbags", "pybullet"):
        assert versions[pkg] not in ("", "absent"), pkg
    assert len(meta["git_revision"]) >= 7 and meta["git_revision"] != "unknown"
    assert meta["platform"] and meta["python"] and meta["renderer"] in ("egl", "tiny")
    assert set(atts) >= {s.ATTACH_SCENARIO, s.ATTACH_URDF}
    assert tomllib.loads(atts[s.ATTACH_SCENARIO].decode())["name"] == "paper"
    assert atts[s.ATTACH_URDF].decode() == urdf_text()
    assert open_log(rec.path).truncated_at is None


# ------------------------------------------------------------------- the CLI
def test_cli_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"somebody's log\x00\x01")
    rc = main(cli("--scenario", PAPER, "--width", 160, "--steps", 3, "-o", out))
    err = capsys.readouterr().err
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(out) in lines[0]
    assert out.read_bytes() == b"somebody's log\x00\x01"
    assert not Path(str(out) + ".partial").exists()


def test_cli_force_overwrites_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"old")
    rc = main(cli("--scenario", PAPER, "--width", 160, "--steps", 5, "--seed", 7, "-o", out,
                  "--force", "--json"))
    stdout = capsys.readouterr().out
    assert rc == 0
    d = json.loads(stdout)  # exactly one JSON object
    assert isinstance(d, dict)
    assert d["steps"] == 5 and d["renderer"] in ("egl", "tiny")
    assert d["vta_calls"] >= 1 and d["vta_calls"] <= 5 and d["mpc_solves"] == d["vta_calls"]
    for key in ("final_error_px_truth", "final_error_px_tracked"):
        assert isinstance(d[key], float) and np.isfinite(d[key]), key
    assert "final_error_px" not in d
    reader = open_log(out)
    assert reader.steps == 5 and reader.meta["seed"] == "7"


def test_cli_rejects_invalid_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("horizon = 6", "horizon = -3"))
    out = tmp_path / "never.mcap"
    rc = main(cli("--scenario", bad, "-o", out, "--steps", 3))
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1
    assert str(bad) in err and "horizon" in err
    assert not out.exists() and not Path(str(out) + ".partial").exists()


# --------------------------------------------------- interrupted recordings
def start_recording(out: Path, steps: int = 400) -> subprocess.Popen[str]:
    """``stibvs-record`` in a subprocess: the paper scenario with pixel noise, 320x240."""
    scenario = out.with_suffix(".toml")
    scenario.write_text(dump_toml(load_scenario(PAPER).replace(noise=NOISY).to_dict()))
    return subprocess.Popen(
        [sys.executable, "-m", "sim_recorder.cli", "--scenario", str(scenario), "--width", "320",
         "--steps", str(steps), "-o", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_partial(proc: subprocess.Popen[str], partial: Path, size: int) -> None:
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the recorder exited ({proc.returncode}) early: {out}{err}")
        if partial.exists() and partial.stat().st_size > size:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"{partial} did not grow past {size} bytes in 60 s")


def test_ctrl_c_finishes_a_valid_shorter_log(tmp_path: Path) -> None:
    out = tmp_path / "sigint.mcap"
    partial = Path(str(out) + s.PARTIAL_SUFFIX)
    proc = start_recording(out)
    wait_for_partial(proc, partial, 100_000)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert "interrupted" in (stdout + stderr).lower()
    assert out.exists() and not partial.exists()
    reader = open_log(out)
    assert reader.truncated_at is None
    assert reader.steps >= 1 and reader.steps < 400
    assert reader.last_step == reader.steps - 1
    assert sum(1 for _ in reader.iter_steps()) == reader.steps


def test_sigkill_leaves_a_readable_partial(tmp_path: Path) -> None:
    out = tmp_path / "sigkill.mcap"
    partial = Path(str(out) + s.PARTIAL_SUFFIX)
    proc = start_recording(out)
    wait_for_partial(proc, partial, 2 << 20)  # >= 1 complete 1 MiB chunk (+ the open one)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert partial.exists() and not out.exists()
    reader = open_log(partial)
    assert reader.truncated_at is not None and reader.truncated_at <= partial.stat().st_size
    assert reader.steps >= 1 and reader.last_step == reader.steps - 1
    assert reader.meta["scenario"] == "paper" and s.ATTACH_URDF in reader.attachments
    res = replay_log(partial, {}, plant="log")
    assert res.plant == "log"
    assert res.result.steps >= 1 and res.result.steps <= reader.steps
    assert any(n.startswith("the log is cut off (no footer") for n in res.notes)
    hist = load_history(partial)
    assert hist.input.steps == reader.steps and hist.truncated_at == str(reader.truncated_at)
    assert hist.audit_source == "tracked" and hist.input.audit_features.shape[0] == reader.steps


# ------------------------------------------------------------- determinism
def test_same_seed_same_payloads_other_seed_differs(rec: Recorded, tmp_path: Path) -> None:
    again = record(small(noise=NOISY), tmp_path / "again.mcap")
    other = record(small(noise=NOISY, run={"seed": 2017}), tmp_path / "other.mcap")
    h1, n1 = payload_hash(rec.path)
    h2, n2 = payload_hash(again.path)
    h3, _ = payload_hash(other.path)
    assert n1 == n2 > STEPS * len(PER_STEP)
    assert h1 == h2
    assert h3 != h1


def _declared_ms_fields(msgtype: str) -> set[str]:
    """The fields the ``.msg`` file of ``msgtype`` declares in [ms] (the timings)."""
    text = (s.MSG_DIR / f"{msgtype.rsplit('/', 1)[1]}.msg").read_text(encoding="utf-8")
    out = set()
    for line in text.splitlines():
        decl, _, comment = line.partition("#")
        parts = decl.split()
        if len(parts) == 2 and "[ms]" in comment:
            out.add(parts[1])
    return out


def test_timing_fields_are_all_that_is_dropped() -> None:
    """The hash drops exactly the fields the schema declares in [ms], in exactly the types
    that have them, and nothing else (the expectation is read from the .msg files)."""
    ts = s.typestore()
    ours = sorted({t for t in s.TOPICS.values() if t.startswith(f"{s.PACKAGE}/")})
    declared = {t: _declared_ms_fields(t) for t in ours}
    assert {t for t, f in declared.items() if f} == TIMED_TYPES
    for msgtype in ours:
        names = {f[0] for f in ts.fielddefs[msgtype][1]}
        assert declared[msgtype] <= names, msgtype
        dropped = names & TIMING_FIELDS if msgtype in TIMED_TYPES else set()
        assert dropped == declared[msgtype], msgtype
    assert set().union(*declared.values()) == TIMING_FIELDS
    for topic, msgtype in s.TOPICS.items():  # the standard types carry no timing
        if not msgtype.startswith(f"{s.PACKAGE}/"):
            names = {f[0] for f in ts.fielddefs[msgtype][1]}
            assert not names & TIMING_FIELDS, topic


# --------------------------------------------------------- every scenario
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_records(path: Path, tmp_path: Path) -> None:
    out = tmp_path / f"{path.stem}.mcap"
    rc = main(cli("--scenario", path, "--width", 320, "--steps", 10, "-o", out, "--json"))
    assert rc == 0
    topics, counts, steps = anyreader_counts(out)
    assert topics == channels(load_scenario(path))
    triggered = {int(m.k) for _, m in steps if m.triggered}
    assert [int(m.k) for _, m in steps] == list(range(10)) and 0 in triggered
    check_counts(counts, 10, triggered)


def test_a_plan_through_the_arms_map_is_logged_and_reproduced(tmp_path: Path) -> None:
    """``mpc.actuation = "plant"``: the map of every solve is on its topic, the plans
    predict with it (the plan's states are (5) over ``M V``), and the replay on the log
    gives the OCP the logged maps, so it reproduces the recording bit for bit."""
    from replay.stack.model import predict

    sc = small(20, mpc={"actuation": "plant"})
    out = tmp_path / "map.mcap"
    record(sc, out, renderer="tiny")
    hist = load_history(out)
    assert s.T_ACTUATION_MAP in open_log(out).topics
    triggers = [r for r in hist.input.records if r.plan is not None]
    assert triggers and all(r.actuation_map is not None for r in triggers)
    first = triggers[0]
    assert first.actuation_map is not None and first.plan is not None and first.depths is not None
    moved = first.plan.inputs @ first.actuation_map.T
    want = predict(first.plan.states[0], moved, first.depths, sc.camera.focal_px, sc.mpc.dt)
    np.testing.assert_allclose(first.plan.states, want, atol=1e-6)
    assert not np.allclose(first.actuation_map, np.eye(6), atol=1e-3)  # the arm's, not I
    res = replay_log(out, {}, plant="log")
    assert res.reproduced is True, res.comparison


def test_joint_rate_rows_are_logged_kept_and_reproduced(tmp_path: Path) -> None:
    """The realisable set through the Jacobian (``mpc.joint_rate_limits``): the joint-rate
    map of every solve is on its topic,
    every plan keeps the rows, and the replay on the log reproduces the recording."""
    limits = [0.8, 0.8, 1.0] + [1.5707963267948966] * 5
    sc = small(20, mpc={"input_set": "realisable", "v_real": [], "joint_rate_limits": limits,
                        "actuation": "plant"})
    out = tmp_path / "rates.mcap"
    record(sc, out, renderer="tiny")
    assert s.T_ACTUATION_RATES in open_log(out).topics
    triggers = [r for r in load_history(out).input.records if r.plan is not None]
    bound = 0.9 * np.asarray(limits)
    for r in triggers:
        assert r.rate_map is not None and r.plan is not None
        assert np.all(np.abs(r.plan.inputs @ r.rate_map.T) <= bound + 1e-6), r.k
    assert replay_log(out, {}, plant="log").reproduced is True
