"""The ``skips`` audit, the gate's ``max_uncertified_skips`` and the comparison's columns
on constructed histories: a run whose skips are certified passes, one with an uncertified
skip fails and names its step."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from replay.config.ximodel import XiModel
from replay.engine.summary import run_metric
from verify.analysis.compare import input_row
from verify.audits.skips import audit_skips
from verify.budget.gate import gate

ROOT = Path(__file__).resolve().parents[3]
TINY = XiModel(eps_trk=0.01, xi0=0.05, k1=0.0, k2=0.0, width=640)


def _budget(tmp: Path, max_uncertified_skips: int) -> Path:
    p = tmp / "budget.toml"
    p.write_text(f"""format = 1
name = "skips"
platform = "{ROOT / "datasets" / "platforms" / "laptop.toml"}"
max_vta_calls = -1
max_mpc_solves = -1
max_vta_p95_rel = -1
max_mpc_p95_rel = -1
max_compute_rel = -1
max_energy_j = -1
min_reduction = -1
max_final_error_px_tracked = -1
max_lemma2_violations = -1
max_assumption_violations = -1
max_uncertified_skips = {max_uncertified_skips}
""")
    return p


def _failed(junit: Path) -> set[str]:
    return {str(c.get("name")) for c in ET.parse(junit).getroot().findall("testcase")
            if c.find("failure") is not None}


def test_certified_skips_pass(build: Any, scenario: Any) -> None:
    sc = scenario.replace(trigger={"policy": "certified"}).model_copy(update={"xi_model": TINY})
    inp = build(sc=sc, policy="certified", noise_px=0.001, steps=30, start_scale=1.0)
    a = audit_skips(inp)
    m = run_metric(inp.records)
    assert m.skips > 0 and m.uncertified_skips == 0 and a.passed
    assert a.numbers["skips"] == m.skips and a.numbers["calls"] == m.calls
    assert 0.0 < a.numbers["certified_steps_share"] <= 1.0


def test_an_uncertified_skip_fails(build: Any, tmp_path: Path) -> None:
    # triggers at 0, 3, 6, ...: d = 3 everywhere, certified in one run, not in the other
    inp = build(steps=20, d_fn=lambda k, s: 3)
    bad = build(steps=20, d_fn=lambda k, s: 3, certified=False)
    assert audit_skips(inp).passed
    a = audit_skips(bad)
    assert not a.passed and a.numbers["uncertified_skips"] == a.numbers["skips"] == 7
    assert a.steps[:2] == (0, 3) and "first at step 0 (d = 3)" in a.summary
    assert a.numbers["certified_steps_share"] == 0.0
    row = input_row(bad, "bad.mcap")
    assert (row.skips, row.uncertified_skips, row.certified_steps_share) == (7, 7, 0.0)
    assert "skips" in row.failed_audits.split()
    logs = [("good", inp), ("bad", bad)]
    junit, md = tmp_path / "j.xml", tmp_path / "s.md"
    assert gate(_budget(tmp_path, 0), logs, junit, md) == 1
    assert _failed(junit) == {"max_uncertified_skips"}
    assert "| bad | max_uncertified_skips | 7 | 0 |" in md.read_text()
    assert gate(_budget(tmp_path, 7), logs, junit, md) == 0
