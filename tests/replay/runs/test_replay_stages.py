"""The per-stage timing of the replay benchmark (``bench/replay.py``) on a short recording.

(That every trigger frame is decoded and tracked is checked in ``test_replay.py``.)
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from replay.log.reader_process import can_fork
from replay.runs.cpus import CpuChoice

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def bench_replay() -> ModuleType:
    if str(ROOT) not in sys.path:  # bench/ is not an installed package
        sys.path.insert(0, str(ROOT))
    return importlib.import_module("bench.replay")


def test_stage_breakdown_is_a_partition_of_the_wall_time(
    bench_replay: ModuleType, recorded_log: Path
) -> None:
    cpu = max(os.sched_getaffinity(0))
    out = bench_replay.run_child("replay", recorded_log, [cpu])  # replay_log, on one CPU
    assert out["affinity"] == [cpu]
    st = out["stages_ms"]
    assert set(st) == set(bench_replay.STAGES)
    assert all(v >= -1e-6 for v in st.values()), st
    assert sum(st.values()) == pytest.approx(out["wall_ms"], rel=1e-6)
    # the measured stages are real work: every trigger frame decoded, tracked, solved, decided
    assert out["steps"] == 30 and out["mpc_solves"] == out["vta_calls"] >= 1
    for stage in ("setup", "read", "decode", "track", "solve", "decide", "write", "compare"):
        assert st[stage] > 0.0, stage
    assert out["reproduced"] is True


def test_replay_log_fills_its_stage_times_in_a_shadow_replay(recorded_log: Path,
                                                             tmp_path: Path) -> None:
    from replay.engine.engine import StageTimes
    from replay.runs.log import replay_log

    times = StageTimes()
    rr = replay_log(recorded_log, {"trigger": {"policy": "periodic"}}, plant="log",
                    output=tmp_path / "trace.mcap", times=times)
    assert rr.result.vta_calls == rr.result.steps == 30 and rr.reproduced is None
    assert times.setup > 0 and times.observe > 0 and times.decide > 0 and times.finish > 0
    assert set(times.sinks) == {"ReproductionSink", "WriterSink"}


@pytest.mark.parametrize("ahead", [False, True])
def test_decode_ahead_replays_like_inline_decoding(recorded_log: Path, ahead: bool) -> None:
    from replay.engine.build import build_engine
    from replay.engine.engine import HistorySink
    from replay.log import open_log
    from replay.log.provenance import logged_scenario
    from replay.plants.logplant import LogPlant
    from replay.runs.reproduce import ReproductionSink

    reader = open_log(recorded_log)
    sc = logged_scenario(reader)
    plant = LogPlant(reader, reader_process=ahead)
    cmp_sink, hist = ReproductionSink(plant, strict=True), HistorySink()
    try:
        res = build_engine(sc).run(plant, sc.run.steps, sinks=[cmp_sink, hist])
    finally:
        plant.close()
    assert plant.info()["reader_process"] is ahead
    assert cmp_sink.cmp.reproduced and res.steps == 30
    assert plant.frames_decoded == res.vta_calls >= 1


def test_decode_ahead_hands_a_read_error_to_the_engine(
        recorded_log: Path, flipped_after_open: Callable[[Path], tuple[Path, Any]]) -> None:
    """A chunk that turns corrupt after the log was opened: the reading process's
    ``LogError`` comes out of ``observe`` in the engine's thread, as inline reading's."""
    from replay.errors import LogError
    from replay.plants.logplant import LogPlant

    bad, reader = flipped_after_open(recorded_log)
    plant = LogPlant(reader, reader_process=True)
    try:
        # where the middle byte lands in the chunk decides which check sees it first
        with pytest.raises(LogError, match=f"^{bad}: (CRC mismatch|corrupt chunk)"):
            for k in range(reader.steps + 1):
                plant.observe(k, need_image=True)
    finally:
        plant.close()


def _equal(x: Any, y: Any) -> bool:
    """Field by field, arrays by dtype, shape and bytes, NaN equal to NaN; the VTA, MPC
    and decode times are not compared (they differ from run to run)."""
    import math
    from dataclasses import fields, is_dataclass

    import numpy as np

    if is_dataclass(x) and not isinstance(x, type):
        skip = {"ms", "cpu_ms", "solve_ms", "decode_ms"}
        return type(x) is type(y) and all(_equal(getattr(x, f.name), getattr(y, f.name))
                                          for f in fields(x) if f.name not in skip)
    if isinstance(x, np.ndarray):
        return (isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                and x.tobytes() == y.tobytes())
    if isinstance(x, tuple | list):
        return (type(x) is type(y) and len(x) == len(y)
                and all(_equal(a, b) for a, b in zip(x, y, strict=True)))
    if isinstance(x, float) and isinstance(y, float) and math.isnan(x):
        return math.isnan(y)
    return bool(x == y)


@pytest.mark.parametrize("overrides", [{}, {"mpc": {"q": 2.0}}])
@pytest.mark.skipif(not can_fork(), reason="no fork: no reader process")
def test_tracking_ahead_replays_like_tracking_inline(
        recorded_log: Path, overrides: dict[str, Any]) -> None:
    """With two CPUs the reading process tracks the recorded trigger frames with the
    recording's predictions; the engine takes a call only where its own prediction is the
    same, so the records are those of inline tracking, bit for bit: all of them taken on a
    reproduction, fewer where other weights move the plans (and the predictions)."""
    from replay.engine.engine import HistorySink
    from replay.runs.log import replay_log

    runs = {}
    for cpus in ("1", "2"):
        hist = HistorySink()
        rr = replay_log(recorded_log, overrides, plant="log", sinks=(hist,), cpus=cpus)
        runs[cpus] = (rr, hist.records)
    (inline, rec0), (aside, rec1) = runs["1"], runs["2"]
    assert inline.result.vta_calls_ahead == 0
    assert (inline.cpus, aside.cpus) == (CpuChoice(1, "--cpus 1"), CpuChoice(2, "--cpus 2"))
    assert len(rec0) == len(rec1) == 30 and _equal(rec0, rec1)
    calls = aside.result.vta_calls
    if not overrides:
        assert aside.reproduced is True and aside.result.vta_calls_ahead == calls >= 1
    else:  # the first trigger's prediction is s(0) for both; later plans differ
        # and only that one: the tracker finds these dots from either prediction, so the
        # records cannot tell a call taken for another prediction; the count can (an
        # acceptance that ignores the prediction takes 18 of the 30 here)
        assert calls > 1 and aside.result.vta_calls_ahead == 1
    assert aside.result.vta_ms_ahead > 0.0
    js = aside.to_dict()  # what stibvs-replay --json prints
    assert (js["vta_calls_ahead"], js["vta_ms_ahead"]) == (
        aside.result.vta_calls_ahead, aside.result.vta_ms_ahead)
    assert (js["cpus"], js["cpus_reason"]) == (2, "--cpus 2")


@pytest.mark.skipif(not can_fork(), reason="no fork: no reader process")
def test_the_reading_process_estimates_the_depths_of_the_calls_it_tracks(
        recorded_log: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """With ``mpc.depth = "estimated"`` the reading process also runs PnP on the features
    it tracked: on a reproduction on two CPUs the engine's process runs none (a forked
    child's calls do not count here), on one CPU one per solve; the records are equal."""
    from replay.engine.engine import Engine, HistorySink
    from replay.log import open_log
    from replay.runs.log import logged_scenario, replay_log

    assert logged_scenario(open_log(recorded_log)).mpc.depth == "estimated"
    calls: list[int] = []
    real = Engine.estimated_depths

    def counted(self: Engine, measured: Any) -> Any:
        calls.append(1)
        return real(self, measured)

    monkeypatch.setattr(Engine, "estimated_depths", counted)
    got = {}
    for cpus in ("1", "2"):
        calls.clear()
        hist = HistorySink()
        rr = replay_log(recorded_log, {}, plant="log", sinks=(hist,), cpus=cpus)
        got[cpus] = (len(calls), rr, hist.records)
    (n1, one, rec1), (n2, two, rec2) = got["1"], got["2"]
    assert one.reproduced is True and two.reproduced is True
    assert n1 == one.result.mpc_solves >= 1 and n2 == 0
    assert _equal(rec1, rec2)
