"""The run metric (calls, skips, uncertified skips, certified steps share) as a pure
function of a history, and the engine's summary saying the same numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.config.scenario import load_scenario
from replay.engine.build import build_engine
from replay.engine.engine import HistorySink
from replay.engine.summary import RunMetric, run_metric
from replay.plants.kinematic import KinematicPlant
from replay.types import Decision, StepRecord

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def _history(triggers: dict[int, tuple[int, bool]], steps: int) -> list[StepRecord]:
    """Steps 0..steps-1; ``triggers``: step -> (d, certified) of its decision."""
    out = []
    for k in range(steps):
        dec = triggers.get(k)
        out.append(StepRecord(
            k=k, t_ns=k * 100_000_000, triggered=dec is not None, command=np.zeros(6),
            decision=None if dec is None else Decision(d=dec[0], policy="t",
                                                       certified=dec[1])))
    return out


def test_metric_of_a_history() -> None:
    # 0: d = 3 certified; 3: d = 1 uncertified; 4: d = 2 uncertified; 6: d = 2 certified,
    # cut short by a trigger at 7 (d = 2 certified, the run ends at 8)
    recs = _history({0: (3, True), 3: (1, False), 4: (2, False), 6: (2, True),
                     7: (2, True)}, 9)
    m = run_metric(recs)
    assert m == RunMetric(steps=9, calls=5, skips=4, uncertified_skips=1, certified_steps=6)
    assert m.certified_steps_share == 6 / 9
    assert m.to_dict()["uncertified_skips"] == 1
    assert "uncertified_skips 1" in m.line()


def test_d1_triggers_skip_nothing() -> None:
    m = run_metric(_history({k: (1, False) for k in range(5)}, 5))
    assert (m.calls, m.skips, m.uncertified_skips, m.certified_steps) == (5, 0, 0, 0)
    assert np.isnan(run_metric([]).certified_steps_share)


def _run(policy: str, steps: int) -> tuple[RunMetric, list[StepRecord]]:
    sc = load_scenario(PAPER).replace(trigger={"policy": policy},
                                      run={"tracker": "ideal", "steps": steps})
    hist = HistorySink()
    res = build_engine(sc).run(KinematicPlant(sc), steps, sinks=[hist])
    assert res.to_dict()["skips"] == res.metric.skips
    return res.metric, hist.records


def test_summary_is_the_metric_of_the_history() -> None:
    fixed, recs = _run("fixed:3", 30)
    assert fixed == run_metric(recs)
    assert fixed.skips == fixed.calls == 10  # every trigger skips 2 steps
    # (19) fails at d = 3 on the approach: fixed:K's skips are not certified
    assert fixed.uncertified_skips > 0
    assert fixed.certified_steps == 3 * (fixed.calls - fixed.uncertified_skips)
    periodic, recs = _run("periodic", 10)
    assert periodic == run_metric(recs) and (periodic.calls, periodic.skips) == (10, 0)
