"""Budget files: validation errors name the file, the key and the range; evaluation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from replay.log.provenance import calibrate, calibration_meta, logged_calibration
from verify.budget.budgets import budget_from_dict, evaluate, load_budget
from verify.errors import VerifyError

ROOT = Path(__file__).resolve().parents[3]

BASE: dict[str, Any] = {
    "format": 1, "name": "t", "platform": "../platforms/laptop.toml",
    "max_vta_calls": 10, "max_mpc_solves": -1, "max_vta_p95_rel": 2.0,
    "max_mpc_p95_rel": -1, "max_compute_rel": -1, "max_energy_j": 100.0,
    "min_reduction": 0.5, "max_final_error_px_tracked": 1.0, "max_lemma2_violations": 0,
    "max_assumption_violations": -1,
}


def test_budget_files_load() -> None:
    for name in ("ci", "paper"):
        b = load_budget(ROOT / "datasets" / "budgets" / f"{name}.toml")
        assert b.name == name and b.platform.exists()


@pytest.mark.parametrize(("change", "match"), [
    ({"max_vta_calls": 1.5}, "b.toml: key 'max_vta_calls' must be an integer"),
    ({"max_vta_calls": -2}, r"'max_vta_calls' = -2 is out of range \[-1, "),
    ({"min_reduction": 1.5}, r"'min_reduction' = 1.5 is out of range \[-1, 1\]"),
    ({"min_reduction": -0.5}, r"'min_reduction' = -0.5 .*-1 \(no limit\) or \[0, 1\]"),
    ({"max_energy_j": "big"}, "'max_energy_j' must be a number"),
    ({"max_energy_j": True}, "'max_energy_j' must be a number"),
    ({"maximum_calls": 3}, "b.toml: unknown key 'maximum_calls'"),
    ({"format": 3}, "only format 1"),
])
def test_budget_validation(change: dict[str, Any], match: str) -> None:
    with pytest.raises(VerifyError, match=match):
        budget_from_dict({**BASE, **change}, "b.toml")


def test_budget_missing_key_and_bad_file(tmp_path: Path) -> None:
    d = dict(BASE)
    del d["max_final_error_px_tracked"]
    with pytest.raises(VerifyError, match=r"b\.toml: missing key 'max_final_error_px_tracked'"):
        budget_from_dict(d, "b.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("format = = 1\n")
    with pytest.raises(VerifyError, match="not valid TOML"):
        load_budget(bad)
    with pytest.raises(VerifyError, match="no such file"):
        load_budget(tmp_path / "none.toml")


def test_evaluate() -> None:
    b = budget_from_dict(BASE, "b.toml")
    nums = {"vta_calls": 12.0, "mpc_solves": 12.0, "vta_p95_ms": 3.0, "energy_j": 50.0,
            "reduction": 0.6, "final_error_px_tracked": 0.5, "lemma2_violations": 0.0}
    crits = {c.name: c for c in evaluate(b, "log1", nums, calibration_ms=2.0)}
    assert len(crits) == 10 and all(c.log == "log1" for c in crits.values())
    assert not crits["max_vta_calls"].passed and "12" in crits["max_vta_calls"].message
    assert crits["max_vta_p95_rel"].value == pytest.approx(1.5)  # 3 ms / 2 ms
    assert crits["max_vta_p95_rel"].passed
    assert crits["max_mpc_solves"].passed and "no limit" in crits["max_mpc_solves"].message
    assert crits["min_reduction"].passed and crits["max_energy_j"].passed
    # a limited number that was not measured fails
    crits = {c.name: c for c in evaluate(b, "l", {}, calibration_ms=2.0)}
    assert not crits["max_final_error_px_tracked"].passed
    assert "not measured" in crits["max_final_error_px_tracked"].message
    assert crits["max_assumption_violations"].passed  # -1: no limit


def test_calibrate_statistics_come_from_the_clock() -> None:
    ticks = iter([0.0, 0.003, 1.0, 1.001, 2.0, 2.010])  # workloads of 3, 1 and 10 ms
    cal = calibrate(reps=3, clock=lambda: next(ticks))
    assert cal == pytest.approx({"median_ms": 3.0, "min_ms": 1.0, "max_ms": 10.0,
                                 "spread_rel": 3.0, "reps": 3.0})


def test_calibrate_times_the_workload() -> None:
    """1000 numpy products and a 20000-step loop cannot take under 0.1 ms."""
    cal = calibrate(reps=3)
    assert 0.1 < cal["min_ms"] <= cal["median_ms"] <= cal["max_ms"]


def test_calibration_round_trips_through_metadata() -> None:
    cal = {"median_ms": 6.5, "min_ms": 6.0, "max_ms": 9.25, "spread_rel": 0.5, "reps": 30.0}
    meta = calibration_meta(cal)
    assert set(meta) == {"calibration_median_ms", "calibration_min_ms", "calibration_max_ms",
                         "calibration_reps"}
    assert logged_calibration(meta) == pytest.approx(cal)
    assert logged_calibration({}) is None
    assert logged_calibration({**meta, "calibration_median_ms": "0"}) is None
    assert logged_calibration({**meta, "calibration_min_ms": "fast"}) is None


def test_old_final_error_key_is_an_alias() -> None:
    d = {k: v for k, v in BASE.items() if k != "max_final_error_px_tracked"}
    b = budget_from_dict({**d, "max_final_error_px": 3.0}, "b.toml")
    assert b.limits["max_final_error_px_tracked"] == 3.0
    with pytest.raises(VerifyError, match="both given"):
        budget_from_dict({**BASE, "max_final_error_px": 3.0}, "b.toml")
