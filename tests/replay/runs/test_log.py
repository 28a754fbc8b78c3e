"""Round trips of the replay engine over real (short) recordings, and its bad inputs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from replay.cli.main import main
from replay.log import LogWriter, decode_image, open_log
from replay.runs.log import replay_log
from replay.types import EventKind

KEYS = {"log", "policy", "recorded_policy", "plant", "steps", "vta_calls", "mpc_solves",
        "final_error_px_truth", "final_error_px_tracked", "reproduced", "diverged_at_step",
        "vta_ms_total", "mpc_ms_total"}


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, dict]:  # type: ignore[type-arg]
    code = main(argv)
    out = capsys.readouterr().out
    return code, json.loads(out) if out.strip() else {}


def test_same_policy_reproduces(recorded_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, js = _json(capsys, [str(recorded_log), "--policy", "self", "--json",
                              "--expect-reproduce"])
    assert code == 0
    assert js.keys() >= KEYS
    assert js["reproduced"] is True and js["diverged_at_step"] is None
    assert js["plant"] == "log" and js["recorded_policy"] == "self"
    assert js["steps"] == 30 and 1 <= js["vta_calls"] <= 30
    assert js["cpus"] in (1, 2) and js["cpus_reason"].startswith("auto: ")


def test_the_replay_says_which_cpus_it_used(recorded_log: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    code, js = _json(capsys, [str(recorded_log), "--json", "--cpus", "1"])
    assert code == 0 and (js["cpus"], js["cpus_reason"]) == (1, "--cpus 1")
    assert js["reproduced"] is True and js["vta_calls_ahead"] == 0
    assert main([str(recorded_log), "--cpus", "1"]) == 0
    assert "1 CPU (--cpus 1)" in capsys.readouterr().out
    code, js = _json(capsys, [str(recorded_log), "--json", "--plant", "kinematic"])
    assert (js["cpus"], js["cpus_reason"]) == (1, "the kinematic plant reads no log")


def test_every_trigger_frame_is_decoded_and_tracked(recorded_log: Path) -> None:
    from replay.engine.build import build_engine
    from replay.engine.engine import HistorySink
    from replay.log.provenance import logged_scenario
    from replay.plants.logplant import LogPlant

    reader = open_log(recorded_log)
    sc = logged_scenario(reader)
    plant = LogPlant(reader)
    hist = HistorySink()
    res = build_engine(sc).run(plant, sc.run.steps, sinks=[hist])
    assert plant.frames_decoded == res.vta_calls
    assert all(r.track is not None and r.track.ms > 0 for r in hist.records if r.triggered)


def test_other_policy_on_log_is_a_shadow_replay(recorded_log: Path) -> None:
    res = replay_log(recorded_log, {"trigger": {"policy": "periodic"}}, plant="log")
    assert res.reproduced is None
    assert any("shadow" in n for n in res.notes)
    assert res.result.vta_calls == res.result.steps  # periodic triggers at every step


def test_auto_picks_sim_for_another_policy_and_sim_log_reproduces(
    recorded_log: Path, tmp_path: Path
) -> None:
    out = tmp_path / "periodic.sim.mcap"
    res = replay_log(recorded_log, {"trigger": {"policy": "periodic"}}, output=out)
    assert res.plant == "sim" and Path(res.output or "") == out
    again = replay_log(out, {}, plant="auto")
    assert again.plant == "log" and again.reproduced is True


def _rewrite(src: Path, dst: Path, edit, chunk_size: int = 1 << 20) -> None:  # type: ignore[no-untyped-def]
    from replay.log.provenance import logged_scenario

    reader = open_log(src)
    cam = logged_scenario(reader).camera
    w = LogWriter(dst, meta=dict(reader.meta), attachments=dict(reader.attachments),
                  width=cam.width, height=cam.height, focal_px=cam.focal_px,
                  chunk_size=chunk_size)
    for step in reader.iter_steps():
        w.add_step(edit(step.record), decode_image(step))
    w.finish()


def test_decisions_do_not_read_logged_decisions(recorded_log: Path, tmp_path: Path) -> None:
    stripped = tmp_path / "stripped.mcap"
    _rewrite(recorded_log, stripped, lambda r: dataclasses.replace(
        r, track=None, measured=None, plan=None, decision=None, depths=None))
    topics = open_log(stripped).topics
    assert "/stibvs/plan" not in topics or topics["/stibvs/plan"][1] == 0
    from replay.engine.engine import HistorySink

    def decisions(p: Path) -> list[tuple[int, int]]:
        h = HistorySink()
        replay_log(p, {}, plant="log", sinks=(h,))
        return [(r.k, r.decision.d) for r in h.records if r.decision is not None]

    assert decisions(stripped) == decisions(recorded_log)
    res = replay_log(stripped, {}, plant="log")
    assert res.reproduced is None and res.comparison is not None
    assert res.comparison.diverged_at_step is None
    assert res.no_verdict == ("nothing recorded to compare with: the log has no "
                              "/stibvs/features, /stibvs/plan, /stibvs/trigger messages "
                              "(stripped?)")
    assert f"no reproduction verdict: {res.no_verdict}" in res.notes
    assert replay_log(recorded_log, {}, plant="log").no_verdict is None


def test_expect_reproduce_on_a_stripped_log_says_why(
        recorded_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    stripped = tmp_path / "stripped-plan.mcap"
    _rewrite(recorded_log, stripped, lambda r: dataclasses.replace(r, plan=None))
    code, err = _err(capsys, [str(stripped), "--expect-reproduce"])
    assert code == 2 and err == (
        f"stibvs-replay: error: {stripped}: --expect-reproduce: nothing recorded to compare "
        "with: the log has no /stibvs/plan messages (stripped?)")
    code, js = _json(capsys, [str(stripped), "--json"])
    assert code == 0 and js["reproduced"] is None and js["diverged_at_step"] is None
    assert js["no_verdict"].startswith("nothing recorded to compare with")


def test_expect_reproduce_fails_on_a_tampered_log(recorded_log: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "tampered.mcap"

    def edit(r):  # type: ignore[no-untyped-def]
        if r.plan is not None and r.k > 0:
            return dataclasses.replace(r, plan=dataclasses.replace(r.plan, cost=r.plan.cost * 2))
        return r

    _rewrite(recorded_log, bad, edit)
    code, js = _json(capsys, [str(bad), "--json", "--expect-reproduce"])
    assert code == 1 and js["reproduced"] is False and js["diverged_at_step"] is not None


def _err(capsys: pytest.CaptureFixture[str], argv: list[str]) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


def test_bad_inputs(tmp_path: Path, recorded_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.mcap"
    code, err = _err(capsys, [str(missing)])
    assert code == 2 and str(missing) in err and err.count("\n") == 0
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    code, err = _err(capsys, [str(empty)])
    assert code == 2 and "empty" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    code, err = _err(capsys, [str(junk)])
    assert code == 2 and str(junk) in err
    code, err = _err(capsys, [str(recorded_log), "--sigma", "2"])
    assert code == 2 and "sigma" in err
    code, err = _err(capsys, [str(recorded_log), "--policy", "sometimes"])
    assert code == 2 and "policy" in err


def test_truncated_log_replays_what_is_valid(recorded_log: Path, tmp_path: Path) -> None:
    small = tmp_path / "small-chunks.mcap"
    _rewrite(recorded_log, small, lambda r: r, chunk_size=8 << 10)  # several chunks
    cut = tmp_path / "cut.mcap"
    data = small.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    res = replay_log(cut, {}, plant="log")
    assert 0 < res.result.steps < 30
    assert any(n.startswith("the log is cut off") and "complete step(s)" in n for n in res.notes)


def _first_chunk_offset(data: bytes) -> int:
    """The offset of the first Chunk record (opcode 0x06) of an MCAP file: records are
    opcode (1 byte) + length (u64 LE) + body, after the 8-byte magic."""
    off = 8
    while data[off] != 0x06:
        off += 9 + int.from_bytes(data[off + 1:off + 9], "little")
    return off


def test_crc_failure_is_bad_input(recorded_log: Path, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A flipped bit in the first chunk's uncompressed_crc field (after opcode, length,
    start time, end time and uncompressed size: 1 + 4 * 8 bytes): the records decompress
    fine, only the CRC check can catch it."""
    bad = tmp_path / "flip.mcap"
    data = bytearray(recorded_log.read_bytes())
    chunk = _first_chunk_offset(data)
    data[chunk + 33] ^= 0x01
    bad.write_bytes(bytes(data))
    code, err = _err(capsys, [str(bad)])
    assert code == 2
    assert err.strip() == f"stibvs-replay: error: {bad}: CRC mismatch in chunk at offset {chunk}"


def _with_broken_first_frame(src: Path, dst: Path) -> None:
    """Copy ``src`` record by record with the mcap library, the first PNG frame cut to its
    first 64 bytes (PNG signature and header, no image data): a frame that does not decode
    in a log whose CRCs are all valid (what a camera driver that dies mid-frame writes)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from replay.log import schema as s

    ts = s.typestore()
    cut = False
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile=reader.get_header().profile, library="test")
        for meta in reader.iter_metadata():
            w.add_metadata(meta.name, dict(meta.metadata))
        for att in reader.iter_attachments():
            w.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[channel.schema_id],
                    dict(channel.metadata))
            data = message.data
            if channel.topic == s.T_IMAGE_PNG and not cut:
                msg = ts.deserialize_cdr(data, s.COMPRESSED_IMAGE)
                assert bytes(msg.data[:8]) == b"\x89PNG\r\n\x1a\n"
                msg.data = msg.data[:64]
                data = ts.serialize_cdr(msg, s.COMPRESSED_IMAGE)
                cut = True
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time,
                          message.sequence)
        w.finish()
    assert cut


def test_undecodable_image_is_a_tracker_loss(recorded_png_log: Path, tmp_path: Path) -> None:
    from replay.engine.engine import HistorySink

    dst = tmp_path / "badframe.mcap"
    _with_broken_first_frame(recorded_png_log, dst)
    step0 = next(open_log(dst).iter_steps())
    assert step0.image_bytes and decode_image(step0) is None  # truly undecodable
    h = HistorySink()
    trace = tmp_path / "trace.mcap"
    res = replay_log(dst, {}, plant="log", sinks=(h,), output=trace)
    ev = [str(e) for e in h.records[0].events]
    assert ev[0].startswith("bad_image: the png 160x120 frame of step 0 does not decode: png "
                            "frame: ")  # and why (the decoder's own message, or no picture)
    assert any(n.startswith("1 frame(s) did not decode (each a bad_image event, not tracked); "
                            "the first: png frame: ") for n in res.notes)
    assert "tracker_loss: bad_image, 0 of 4 points: no image" in ev
    assert [e.kind for e in h.records[0].events] == [EventKind.BAD_IMAGE, EventKind.TRACKER_LOSS]
    assert res.result.tracker_losses >= 1 and res.result.steps == 30
    # /stibvs/step.frame_used: the VTA ran on a frame it could read
    from mcap.reader import make_reader

    from replay.log import schema as s

    used: dict[int, bool] = {}
    with open(trace, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic == s.T_STEP:
                m = s.typestore().deserialize_cdr(message.data, s.STEP)
                used[int(m.k)] = bool(m.frame_used)
                assert not m.frame_used or m.triggered
    triggered = {r.k for r in h.records if r.triggered}
    assert used[0] is False and 0 in triggered
    assert {k for k, u in used.items() if u} == triggered - {0}


def test_a_log_without_frames_is_bad_input(recorded_log: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    trace = tmp_path / "trace.mcap"
    replay_log(recorded_log, {}, plant="log", output=trace)
    code, err = _err(capsys, [str(trace)])
    assert code == 2 and str(trace) in err and "no camera frames" in err
    assert "/stibvs/plan" in err  # it lists the topics the log has


def test_timestamps_out_of_order_are_events(recorded_log: Path, tmp_path: Path) -> None:
    from replay.engine.engine import HistorySink

    bad = tmp_path / "order.mcap"
    _rewrite(recorded_log, bad, lambda r: dataclasses.replace(r, t_ns=r.t_ns - 250_000_000)
             if r.k == 6 else r)
    h = HistorySink()
    res = replay_log(bad, {}, plant="log", sinks=(h,))
    assert res.result.steps == 30
    assert any(e.kind is EventKind.TIMESTAMP_ORDER for e in h.records[6].events)


def test_plant_sim_uses_the_urdf_the_log_carries(recorded_log: Path, tmp_path: Path) -> None:
    """The camera mount moved 5 cm along the gripper in the log's URDF attachment: the
    ``sim`` replay's first camera pose moves with it (the packaged URDF would not)."""
    from replay.log.provenance import logged_scenario

    reader = open_log(recorded_log)
    urdf = reader.attachments["youbot.urdf"].decode("utf-8")
    mount = '<origin xyz="-0.04 0 0.09" rpy="0 0 -1.570796"/>'
    assert urdf.count(mount) == 1
    edited = tmp_path / "edited-urdf.mcap"
    cam = logged_scenario(reader).camera
    w = LogWriter(edited, meta=dict(reader.meta),
                  attachments={**reader.attachments,
                               "youbot.urdf": urdf.replace(mount, mount.replace(
                                   "0 0.09", "0 0.14")).encode("utf-8")},
                  width=cam.width, height=cam.height, focal_px=cam.focal_px)
    for step in reader.iter_steps():
        w.add_step(step.record, decode_image(step))
    w.finish()
    poses = []
    for src in (recorded_log, edited):
        out = tmp_path / f"{src.stem}.sim.mcap"
        res = replay_log(src, {}, plant="sim", output=out, steps=1)
        assert any("the URDF the log carries" in n for n in res.notes)
        truth = next(open_log(out).iter_steps()).record.truth
        assert truth is not None
        poses.append(np.asarray(truth.t_wc))
    shift = float(np.linalg.norm(poses[1][:3, 3] - poses[0][:3, 3]))
    assert shift == pytest.approx(0.05, abs=1e-3)


def test_features_missing_at_one_step_diverge_with_a_reason(recorded_log: Path,
                                                            tmp_path: Path) -> None:
    bad = tmp_path / "no-features-at-0.mcap"
    _rewrite(recorded_log, bad, lambda r: dataclasses.replace(r, measured=None, track=None)
             if r.k == 0 else r)
    res = replay_log(bad, {}, plant="log")
    assert res.reproduced is False and res.no_verdict is None
    assert res.comparison is not None and res.comparison.diverged_at_step == 0
    assert res.comparison.divergence == "features present in one run only"
