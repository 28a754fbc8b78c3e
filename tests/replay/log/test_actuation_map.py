"""The OCP's actuation map of a solve (``/stibvs/actuation/map``): written where the run
has ``mpc.actuation = "plant"``, read back bit for bit, absent otherwise; the log plant
gives the OCP the recorded map of each step, so that a replay solves the same problem."""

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


def _with_maps(history: Any) -> list[tuple[StepRecord, Any]]:
    """A random 6x6 map at every plan but one."""
    rng = np.random.default_rng(11)
    out = []
    for rec, img in history:
        if rec.plan is not None and rec.k != 4:
            rec = dataclasses.replace(rec, actuation_map=rng.normal(0, 1, (6, 6)))
        out.append((rec, img))
    return out


def _write(path: Path, history: Any, mpc_actuation: str) -> Path:
    meta = {"mpc_actuation": mpc_actuation} if mpc_actuation else {}
    return write_log(path, history, image_format="none", extra_meta=meta)


def test_actuation_map_round_trip(tmp_path: Path, history: Any) -> None:
    hist = _with_maps(history)
    log = open_log(_write(tmp_path / "map.mcap", hist, "plant"))
    assert s.T_ACTUATION_MAP in log.topics and s.T_ACTUATION not in log.topics
    got = list(log.iter_steps())
    assert sum(r.actuation_map is not None for r, _ in hist) >= 3
    for (want, _), st in zip(hist, got, strict=True):
        back = st.record.actuation_map
        if want.actuation_map is None:
            assert back is None, st.k
        else:
            assert back is not None and back.shape == (6, 6)
            assert back.tobytes() == want.actuation_map.tobytes()  # row i is M's row i


def test_no_map_topic_without_the_key(tmp_path: Path, history: Any) -> None:
    log = open_log(_write(tmp_path / "plain.mcap", _with_maps(history), ""))
    assert s.T_ACTUATION_MAP not in log.topics
    assert all(st.record.actuation_map is None for st in log.iter_steps())


def test_the_log_plant_gives_the_recorded_map(tmp_path: Path, history: Any) -> None:
    hist = _with_maps(history)
    plant = LogPlant(open_log(_write(tmp_path / "map.mcap", hist, "plant")))
    for k, (want, _) in enumerate(hist):
        plant.observe(k, need_image=False)
        got = plant.actuation_map(k)
        if want.actuation_map is None:
            assert got is None, k  # none logged: the OCP takes the identity
        else:
            assert got is not None and got.tobytes() == want.actuation_map.tobytes()
