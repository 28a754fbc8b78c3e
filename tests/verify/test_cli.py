"""``stibvs-verify`` exit codes and outputs on a real (short) recording."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from verify.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _budget(tmp_path: Path, **limits: float) -> Path:
    base = (ROOT / "datasets" / "budgets" / "ci.toml").read_text()
    lines = []
    for line in base.splitlines():
        key = line.split("=")[0].strip()
        if key in limits:
            line = f"{key} = {limits[key]}"
        if key == "platform":
            line = f'platform = "{ROOT / "datasets" / "platforms" / "laptop.toml"}"'
        lines.append(line)
    p = tmp_path / "budget.toml"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_gate_within_and_over_budget(recorded_log: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    loose = _budget(tmp_path, max_vta_calls=1000, max_lemma2_violations=-1,
                    max_assumption_violations=-1, max_energy_j=-1, min_reduction=0.0)
    junit, summ = tmp_path / "j.xml", tmp_path / "s.md"
    code = main(["gate", "--budget", str(loose), str(recorded_log), "--junit", str(junit),
                 "--summary", str(summ)])
    assert code == 0
    cases = ET.parse(junit).getroot().findall("testcase")
    assert len(cases) == 10 and not any(c.find("failure") is not None for c in cases)
    tight = _budget(tmp_path, max_vta_calls=1)
    code = main(["gate", "--budget", str(tight), str(recorded_log), "--junit", str(junit),
                 "--summary", str(summ)])
    assert code == 1
    fails = [c for c in ET.parse(junit).getroot().findall("testcase")
             if c.find("failure") is not None]
    assert [c.get("name") for c in fails if c.get("name") == "max_vta_calls"]
    assert "FAIL" in summ.read_text()
    capsys.readouterr()


def test_gate_bad_input_is_exit_2(recorded_log: Path, tmp_path: Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\nname = 'x'\n")
    assert main(["gate", "--budget", str(bad), str(recorded_log)]) == 2
    assert str(bad) in capsys.readouterr().err
    missing = tmp_path / "none.mcap"
    assert main(["gate", "--budget", str(_budget(tmp_path)), str(missing)]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and err.count("\n") == 1


def test_audit_json(recorded_log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["audit", str(recorded_log), "--json"])
    out = json.loads(capsys.readouterr().out)
    entry = out[str(recorded_log)]
    assert entry["audit_source"] == "tracked"
    assert {"lemma2", "assumption", "theorem1", "condition19", "constraints"} <= entry.keys()
    assert code == (0 if all(v["passed"] for k, v in entry.items()
                             if isinstance(v, dict) and "passed" in v) else 1)
