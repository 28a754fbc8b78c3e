"""Closed-loop replays on a registered plant honour --steps and write a new log."""

from __future__ import annotations

from pathlib import Path

from replay.log import open_log
from replay.runs.log import replay_log

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"


def test_synthetic_plant_replay_honours_steps(tmp_path: Path) -> None:
    out = tmp_path / "what-if.mcap"
    res = replay_log(REF, {"trigger": {"policy": "periodic"}}, plant="synthetic", output=out,
                     steps=7)
    assert res.plant == "synthetic" and res.result.steps == 7 and res.result.vta_calls == 7
    assert res.output == str(out)
    assert sum(1 for _ in open_log(out).iter_steps()) == 7
