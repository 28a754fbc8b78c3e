"""The OCP's maps of a solve: the actuation map (``/stibvs/actuation/map``, with
``mpc.actuation = "plant"``) and the joint-rate map (``/stibvs/actuation/rates``, with
``mpc.joint_rate_limits``). Each is written where the run's metadata asks for it,
read back bit for bit, absent otherwise; the log plant gives the OCP the recorded map of
each step, so that a replay solves the same problem."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from replay.log import open_log
from replay.log import schema as s
from replay.plants.logplant import LogPlant
from replay.types import StepRecord
from tests.replay.log.conftest import write_log

#: (StepRecord field, topic, metadata key and value, rows, the log plant's method)
MAPS = [("actuation_map", s.T_ACTUATION_MAP, ("mpc_actuation", "plant"), 6, "actuation_map"),
        ("rate_map", s.T_ACTUATION_RATES, ("mpc_joint_rates", "plant"), 8, "joint_rate_map")]


def _with_maps(history: Any, field: str, rows: int) -> list[tuple[StepRecord, Any]]:
    """A random map at every plan but one."""
    rng = np.random.default_rng(11)
    out = []
    for rec, img in history:
        if rec.plan is not None and rec.k != 4:
            rec = dataclasses.replace(rec, **{field: rng.normal(0, 1, (rows, 6))})
        out.append((rec, img))
    return out


def _write(path: Path, history: Any, meta: tuple[str, str] | None) -> Path:
    return write_log(path, history, image_format="none", extra_meta=dict([meta] if meta else []))


@pytest.mark.parametrize("field, topic, meta, rows, _method", MAPS)
def test_map_round_trip(tmp_path: Path, history: Any, field: str, topic: str,
                        meta: tuple[str, str], rows: int, _method: str) -> None:
    hist = _with_maps(history, field, rows)
    log = open_log(_write(tmp_path / "map.mcap", hist, meta))
    assert topic in log.topics and s.T_ACTUATION not in log.topics
    assert sum(getattr(r, field) is not None for r, _ in hist) >= 3
    for (want, _), st in zip(hist, list(log.iter_steps()), strict=True):
        mine, back = getattr(want, field), getattr(st.record, field)
        if mine is None:
            assert back is None, st.k
        else:
            assert back is not None and back.shape == (rows, 6)
            assert back.tobytes() == mine.tobytes()  # row i is the map's row i


@pytest.mark.parametrize("field, topic, _meta, rows, _method", MAPS)
def test_no_map_topic_without_the_key(tmp_path: Path, history: Any, field: str, topic: str,
                                      _meta: tuple[str, str], rows: int, _method: str) -> None:
    log = open_log(_write(tmp_path / "plain.mcap", _with_maps(history, field, rows), None))
    assert topic not in log.topics
    assert all(getattr(st.record, field) is None for st in log.iter_steps())


@pytest.mark.parametrize("field, _topic, meta, rows, method", MAPS)
def test_the_log_plant_gives_the_recorded_map(tmp_path: Path, history: Any, field: str,
                                              _topic: str, meta: tuple[str, str], rows: int,
                                              method: str) -> None:
    hist = _with_maps(history, field, rows)
    plant = LogPlant(open_log(_write(tmp_path / "map.mcap", hist, meta)))
    for k, (want, _) in enumerate(hist):
        plant.observe(k, need_image=False)
        got = getattr(plant, method)(k)
        mine = getattr(want, field)
        if mine is None:
            assert got is None, k  # none logged: the OCP takes its default
        else:
            assert got is not None and got.tobytes() == mine.tobytes()
