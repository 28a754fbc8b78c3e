"""The event policy on the PyBullet YouBot: a push of the base inside a certified hold
is seen by the monitor at the next frame, which triggers a call there."""

from __future__ import annotations

from pathlib import Path

from replay.config.scenario import load_scenario, with_xi_model
from replay.engine.engine import HistorySink
from replay.resources import builtin
from replay.types import EventKind
from sim_recorder.record import record

PUSH_STEP = 125  # inside the hold that starts after the approach (about step 100)


def test_a_push_inside_a_certified_interval_triggers_at_the_next_frame(tmp_path: Path) -> None:
    sc = load_scenario(builtin("scenarios", "push"))
    # the push scenario's own model covers the push (no hold fits it): the paper's model
    # certifies holds, the monitor is what must catch the push
    sc = with_xi_model(sc, "paper").replace(
        run={"steps": PUSH_STEP + 10}, trigger={"policy": "event"},
        disturbance={"push_step": PUSH_STEP, "push_steps": 1})
    hist = HistorySink()
    record(sc, tmp_path / "push-event.mcap", sinks=(hist,))
    recs = hist.records
    k_i = max(k for k in range(PUSH_STEP + 1) if recs[k].triggered)
    dec = recs[k_i].decision
    assert dec is not None and dec.certified and dec.d > PUSH_STEP + 1 - k_i  # still held
    seen = recs[PUSH_STEP + 1]  # the push moves the camera during step PUSH_STEP
    assert seen.triggered
    assert [e.kind for e in seen.events].count(EventKind.MONITOR_TRIGGER) == 1
    assert all(not recs[k].triggered for k in range(k_i + 1, PUSH_STEP + 1))
