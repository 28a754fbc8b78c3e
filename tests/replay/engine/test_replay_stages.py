"""The per-stage timing of the replay benchmark (``bench/replay.py``) on a short recording.

(That every trigger frame is decoded and tracked is checked in ``test_replay.py``.)
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def bench_replay() -> ModuleType:
    if str(ROOT) not in sys.path:  # bench/ is not an installed package
        sys.path.insert(0, str(ROOT))
    return importlib.import_module("bench.replay")


def test_stage_breakdown_is_a_partition_of_the_wall_time(
    bench_replay: ModuleType, recorded_log: Path, tmp_path: Path
) -> None:
    out = bench_replay.stage_breakdown(recorded_log, tmp_path / "trace.mcap")
    st = out["stages_ms"]
    assert set(st) == set(bench_replay.STAGES)
    assert all(v >= 0.0 for v in st.values()), st
    assert sum(st.values()) <= out["wall_ms"] * (1 + 1e-9) + 1e-6
    assert sum(st.values()) == pytest.approx(out["wall_ms"], rel=1e-6)
    # the measured stages are real work: every trigger frame decoded, tracked, solved, decided
    assert out["steps"] == 30 and out["frames_decoded"] == out["vta_calls"] >= 1
    for stage in ("setup", "read", "decode", "track", "solve", "decide", "write", "compare"):
        assert st[stage] > 0.0, stage
    assert out["reproduced"] is True  # the instrumented replica replays like replay_log
    assert (tmp_path / "trace.mcap").exists()


def test_stage_breakdown_shadow_policy_decides_every_step(
    bench_replay: ModuleType, recorded_log: Path, tmp_path: Path
) -> None:
    out = bench_replay.stage_breakdown(recorded_log, tmp_path / "trace.mcap", policy="periodic")
    assert out["vta_calls"] == out["frames_decoded"] == out["steps"]
    assert out["reproduced"] is None and out["policy"] == "periodic"
    assert all(v >= 0.0 for v in out["stages_ms"].values())


def test_measured_child_runs_pinned_to_one_cpu(
    bench_replay: ModuleType, recorded_log: Path
) -> None:
    cpu = max(os.sched_getaffinity(0))
    out = bench_replay._child("stages", recorded_log, cpu)
    assert out["affinity"] == [cpu]
    assert out["frames_decoded"] == out["vta_calls"]
    assert sum(out["stages_ms"].values()) == pytest.approx(out["wall_ms"], rel=1e-6)
