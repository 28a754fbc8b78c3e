"""The gate: exit codes 0 and 1, JUnit XML with one testcase per log and criterion."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from replay.log.provenance import calibration_meta
from verify.budget.gate import gate

ROOT = Path(__file__).resolve().parents[3]

LAPTOP = ROOT / "datasets" / "platforms" / "laptop.toml"


def _budget(tmp: Path, max_vta_calls: int, max_vta_p95_rel: float = -1) -> Path:
    p = tmp / "budget.toml"
    p.write_text(f"""format = 1
name = "t"
platform = "{LAPTOP}"
max_vta_calls = {max_vta_calls}
max_mpc_solves = -1
max_vta_p95_rel = {max_vta_p95_rel}
max_mpc_p95_rel = -1
max_compute_rel = -1
max_energy_j = -1
min_reduction = 0.5
max_final_error_px_tracked = 5.0
max_lemma2_violations = 0
max_assumption_violations = 0
""")
    return p


def test_gate_pass_and_fail(build: Any, tmp_path: Path) -> None:
    logs = [("run_a", build(steps=20)), ("run_b", build(steps=20, seed=1))]
    junit, md = tmp_path / "out" / "junit.xml", tmp_path / "out" / "summary.md"
    assert gate(_budget(tmp_path, 100), logs, junit, md) == 0
    suite = ET.parse(junit).getroot()
    assert suite.tag == "testsuite"
    cases = suite.findall("testcase")
    assert len(cases) == 2 * 10
    assert {(c.get("classname"), c.get("name")) for c in cases} >= {("run_a", "max_vta_calls")}
    assert not suite.findall("testcase/failure") and suite.get("failures") == "0"
    assert "| run_a | max_vta_calls |" in md.read_text()

    assert gate(_budget(tmp_path, 3), logs, junit, md) == 1  # 7 triggers each > 3
    suite = ET.parse(junit).getroot()
    failed = [c for c in suite.findall("testcase") if c.find("failure") is not None]
    assert {(c.get("classname"), c.get("name")) for c in failed} == {
        ("run_a", "max_vta_calls"), ("run_b", "max_vta_calls")}
    fail = failed[0].find("failure")
    assert fail is not None and "7" in fail.get("message", "") and "3" in fail.get("message", "")
    assert suite.get("failures") == "2"
    assert "**FAIL**" in md.read_text()


def test_gate_fails_on_planted_assumption_violation(build: Any, tmp_path: Path) -> None:
    logs = [("spiky", build(steps=20, disturb={12: 40.0}))]
    junit, md = tmp_path / "j.xml", tmp_path / "s.md"
    assert gate(_budget(tmp_path, 100), logs, junit, md) == 1
    failed = [c.get("name") for c in ET.parse(junit).getroot().findall("testcase")
              if c.find("failure") is not None]
    assert "max_assumption_violations" in failed


def _cal(median_ms: float) -> dict[str, str]:
    return calibration_meta({"median_ms": median_ms, "min_ms": median_ms,
                             "max_ms": median_ms, "reps": 30.0})


def test_relative_times_use_the_logs_calibration(build: Any, tmp_path: Path) -> None:
    """The VTA calls of ``build`` take 2 ms: 2000x a logged 1 us calibration, 2x a logged
    1 ms one; a log without one is divided by the gate machine's (a few ms)."""
    inp = build(steps=20)
    logs = [("slow_machine", dataclasses.replace(inp, meta=_cal(1.0))),
            ("fast_machine", dataclasses.replace(inp, meta=_cal(1e-3))),
            ("old_log", inp)]
    junit, md = tmp_path / "j.xml", tmp_path / "s.md"
    assert gate(_budget(tmp_path, 100, max_vta_p95_rel=100), logs, junit, md) == 1
    cases = {(c.get("classname"), c.get("name")): c
             for c in ET.parse(junit).getroot().findall("testcase")}
    rel = {log: cases[(log, "max_vta_p95_rel")] for log, _ in logs}
    assert rel["slow_machine"].find("failure") is None
    assert rel["fast_machine"].find("failure") is not None
    assert "2000" in rel["fast_machine"].find("failure").get("message", "")  # type: ignore[union-attr]
    assert rel["old_log"].find("failure") is None
    which = {log: c.find("properties/property").get("value", "")  # type: ignore[union-attr]
             for log, c in rel.items()}
    assert which["slow_machine"].startswith("log's (median 1 ms)")
    assert which["old_log"].startswith("gate machine's")
    text = md.read_text()
    assert "| slow_machine | max_vta_p95_rel | 2 | 100 | log's (median 1 ms) | pass |" in text
    assert "| old_log | max_vta_p95_rel |" in text and "the log has none" in text
    assert cases[("old_log", "max_vta_calls")].find("properties") is None  # counts: none
