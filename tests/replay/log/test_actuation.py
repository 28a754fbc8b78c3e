"""The plant's realised twists of a plan (``/stibvs/actuation``): written with the plan
where the run has ``trigger.actuation = "plant"``, read back bit for bit, absent
otherwise; the log plant answers with them only for the recorded plan's inputs."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from replay.log import open_log
from replay.log import schema as s
from replay.plants.logplant import LogPlant
from replay.types import StepRecord
from tests.replay.log.conftest import write_log


def _with_realised(history: Any) -> list[tuple[StepRecord, Any]]:
    """Realised twists at every plan; at every third, those of 7 steps of V = 0 too, and at
    one of them those alone."""
    rng = np.random.default_rng(7)
    out = []
    for rec, img in history:
        if rec.plan is not None:
            rec = dataclasses.replace(rec, realised=rng.normal(0, 0.1, rec.plan.inputs.shape))
            if rec.k % 3 == 0:
                rec = dataclasses.replace(rec, realised_rest=rng.normal(0, 1e-6, (7, 6)))
            if rec.k == 6:
                rec = dataclasses.replace(rec, realised=None)
        out.append((rec, img))
    return out


def _write(path: Path, history: Any, actuation: str) -> Path:
    meta = {"actuation": actuation} if actuation else {}
    return write_log(path, history, image_format="none", extra_meta=meta)


def test_realised_twists_round_trip(tmp_path: Path, history: Any) -> None:
    hist = _with_realised(history)
    log = open_log(_write(tmp_path / "act.mcap", hist, "plant"))
    assert s.T_ACTUATION in log.topics and s.T_ACTUATION_REST in log.topics
    got = list(log.iter_steps())
    assert any(r.realised_rest is not None for r, _ in hist)
    for (want, _), st in zip(hist, got, strict=True):
        for name in ("realised", "realised_rest"):
            mine, back = getattr(want, name), getattr(st.record, name)
            if mine is None:
                assert back is None, (st.k, name)
            else:
                assert back is not None and back.dtype == np.float64
                assert back.shape == mine.shape and back.tobytes() == mine.tobytes()


def test_no_actuation_topic_without_the_key(tmp_path: Path, history: Any) -> None:
    log = open_log(_write(tmp_path / "plain.mcap", _with_realised(history), ""))
    assert s.T_ACTUATION not in log.topics and s.T_ACTUATION_REST not in log.topics
    assert all(st.record.realised is None and st.record.realised_rest is None
               for st in log.iter_steps())
    assert all(r.realised is None for r, _ in history)  # the shared fixture is untouched
    plain = open_log(write_log(tmp_path / "w.mcap", history, image_format="none"))
    assert s.T_ACTUATION not in plain.topics


def test_the_log_plant_answers_for_the_recorded_inputs_only(tmp_path: Path,
                                                           history: Any) -> None:
    hist = _with_realised(history)
    plant = LogPlant(open_log(_write(tmp_path / "act.mcap", hist, "plant")))
    for k, (want, _) in enumerate(hist):
        plant.observe(k, need_image=False)
        if want.realised_rest is not None:  # asked for V = 0 over as many steps
            rest = plant.realised_twists(k, np.zeros((7, 6)))
            assert rest is not None and rest.tobytes() == want.realised_rest.tobytes()
            assert plant.realised_twists(k, np.zeros((6, 6))) is None
        if want.plan is None or want.realised is None:
            assert plant.realised_twists(k, np.ones((3, 6))) is None
            continue
        got = plant.realised_twists(k, want.plan.inputs.copy())
        assert got is not None and got.tobytes() == want.realised.tobytes()
        other = want.plan.inputs.copy()
        other[0, 0] = np.nextafter(other[0, 0], np.inf)
        assert plant.realised_twists(k, other) is None  # another plan: no model to ask
