"""The event policy's monitor: the blob tracker on rendered frames in
a small window around the prediction; the step triggers when the features leave the tube."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from replay.config.scenario import load_scenario
from replay.engine.build import MONITOR_WINDOW_PX, build_engine
from replay.engine.engine import Loop
from replay.plants.synthetic import render
from replay.types import Certificate, Decision, Observation, Plan

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def _hold(s: np.ndarray) -> Loop:
    beta = tuple(0.5 + 0.01 * j for j in range(21))
    cert = Certificate(phase="hold", bound="eps_hold", error_px=0.1, eps_trk=0.5, beta=beta,
                       cf=(1.0,) * 20, xi=(0.01,) * 20)
    plan = Plan(np.zeros((6, 6)), np.tile(s, (7, 1)), 0.0, 0.0, True, "ok", 1, 0.0, 0.0,
                False, False, 0.0)
    dec = Decision(d=20, policy="event", certified=True, hold=True, certificate=cert)
    return Loop(plan=plan, k_plan=100, next_trigger=120, inputs_used=0, decision=dec)


def test_monitor_inside_and_outside_the_tube() -> None:
    sc = load_scenario(PAPER).replace(trigger={"policy": "event"})
    engine = build_engine(sc)
    assert engine.monitor is not None  # only the event policy has one
    assert build_engine(sc.replace(trigger={"policy": "certified"})).monitor is None
    s = np.asarray(sc.target.desired_features, dtype=float)
    loop = _hold(s)
    assert engine.monitoring(105, loop) and not engine.monitoring(120, loop)
    still = Observation(k=105, t_ns=0, image=render(s))
    mon, left = engine.monitor_step(105, still, loop)
    assert mon.ok and left == ""  # the dots where the hold left them
    pushed = s + np.tile([3.0, 0.0], 4)  # 6 px over 8 coordinates > beta_5 + eps_trk = 1.05
    mon, left = engine.monitor_step(105, Observation(k=105, t_ns=0, image=render(pushed)), loop)
    assert mon.ok and "beta_5 + eps_trk = 1.05 px" in left
    far = s + np.tile([3 * MONITOR_WINDOW_PX, 0.0], 4)  # beyond the window: out of the tube
    _, left = engine.monitor_step(105, Observation(k=105, t_ns=0, image=render(far)), loop)
    assert left != ""
    _, left = engine.monitor_step(105, Observation(k=105, t_ns=0, image=render(s, width=640) * 0
                                               + 255), loop)
    assert left.startswith("monitor lost the features")  # no dots at all
