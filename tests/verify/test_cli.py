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
    keys = ("max_vta_calls", "max_mpc_solves", "max_vta_p95_rel", "max_mpc_p95_rel",
            "max_compute_rel", "max_energy_j", "max_final_error_px_tracked",
            "max_lemma2_violations", "max_assumption_violations")
    loose = _budget(tmp_path, min_reduction=0.0, **dict.fromkeys(keys, -1))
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


def test_audit_reads_a_replay_trace(recorded_log: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    from replay.runs.log import replay_log
    from verify.load import load_history

    trace = tmp_path / "trace.mcap"
    res = replay_log(recorded_log, {}, plant="log", output=trace)
    ld = load_history(trace)
    assert ld.audit_source == "ground truth"  # a trace has no frames, the log's truth
    assert ld.input.steps == res.result.steps
    assert sum(1 for r in ld.input.records if r.track is not None) == res.result.vta_calls
    main(["audit", str(trace), "--json"])
    assert json.loads(capsys.readouterr().out)[str(trace)]["audit_source"] == "ground truth"


def test_report_on_the_reference_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "rep"
    code = main(["report", str(ROOT / "datasets" / "logs"), "-o", str(out), "--json"])
    js = json.loads(capsys.readouterr().out)
    assert code == 0 and (out / "index.html").exists() and (out / "logs.csv").exists()
    assert js  # the machine-readable summary
