"""Round trips of the replay engine over real (short) recordings, and its bad inputs."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from replay.cli.main import main
from replay.engine.replay import replay_log
from replay.log import LogWriter, decode_image, open_log

KEYS = {"log", "policy", "recorded_policy", "plant", "steps", "vta_calls", "mpc_solves",
        "final_error_px", "reproduced", "diverged_at_step", "vta_ms_total", "mpc_ms_total"}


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


def test_every_trigger_frame_is_decoded_and_tracked(recorded_log: Path) -> None:
    from replay.engine.build import build_engine
    from replay.engine.engine import HistorySink
    from replay.engine.replay import logged_scenario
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
    from replay.engine.replay import logged_scenario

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
    assert any("truncated" in n for n in res.notes)


def test_crc_failure_is_bad_input(recorded_log: Path, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "flip.mcap"
    data = bytearray(recorded_log.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    code, err = _err(capsys, [str(bad)])
    assert code == 2 and str(bad) in err


def test_undecodable_image_is_a_tracker_loss(recorded_log: Path, tmp_path: Path) -> None:
    from replay.engine.engine import HistorySink

    reader = open_log(recorded_log)
    dst = tmp_path / "badframe.mcap"
    shutil.copy(recorded_log, tmp_path / "orig.mcap")
    w = LogWriter(dst, meta=dict(reader.meta), attachments=dict(reader.attachments),
                  image_format="raw")
    for step in reader.iter_steps():
        img = decode_image(step)
        if step.k == 0 and img is not None:
            img = img[:10, :10]  # a frame of the wrong size: the tracker reports a bad image
        w.add_step(step.record, img)
    w.finish()
    h = HistorySink()
    res = replay_log(dst, {}, plant="log", sinks=(h,))
    assert res.result.tracker_losses >= 1
    assert any(e.startswith("tracker_loss") for e in h.records[0].events)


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
    assert any(e.startswith("timestamp_order") for e in h.records[6].events)
