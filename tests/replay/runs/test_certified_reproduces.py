"""A ``certified`` recording (PyBullet, approach and hold triggers) replays exactly: the
same decisions and the same certificates, and its own audits pass."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from replay.runs.log import replay_log
from tests.conftest import small_scenario
from verify.load import load_history


@pytest.fixture(scope="module")
def certified_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sim_recorder.record import record

    # at the xi model's own width: its pixel figures scaled to 320 px under-bound the
    # tracker's error there (the README's trade-off section; the audit flags it)
    sc = small_scenario("certified", steps=60, width=640)
    s_star = np.asarray(sc.target.desired_features)
    s0 = np.asarray(sc.target.initial_features)
    # start 2 % of the paper's way from s*, so a hold (V = 0, d up to d_max) starts in 60 steps
    sc = sc.replace(target={"initial_features": [float(x) for x in s_star + 0.02 * (s0 - s_star)]})
    out = tmp_path_factory.mktemp("cert") / "certified.mcap"
    record(sc, out)
    return out


def _certificates(path: Path) -> list[tuple[int, int, object]]:
    recs = load_history(path).input.records
    return [(r.k, r.decision.d, r.decision.certificate) for r in recs if r.decision is not None]


def test_certified_recording_has_approach_and_hold(certified_log: Path) -> None:
    phases = {c.phase for _, _, c in _certificates(certified_log) if c is not None}
    assert phases == {"approach", "hold"}


def test_certified_recording_reproduces_with_its_certificates(certified_log: Path,
                                                              tmp_path: Path) -> None:
    trace = tmp_path / "trace.mcap"
    res = replay_log(certified_log, {}, plant="log", output=trace)
    assert res.policy == "certified" and res.reproduced is True
    assert res.comparison is not None and res.comparison.diverged_at_step is None
    assert _certificates(trace) == _certificates(certified_log)


def test_certified_recording_passes_its_audits(certified_log: Path) -> None:
    from verify.audits.certificates import policy_audits

    loaded = load_history(certified_log)
    audits = policy_audits(loaded.input)
    assert {"certificates", "image_bounds", "hold"} <= set(audits)
    assert all(audits[name].passed for name in ("certificates", "image_bounds", "hold"))
