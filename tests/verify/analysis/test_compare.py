"""``stibvs-verify compare``: rows from real logs, the reduction rule, the outputs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from verify.analysis.compare import CompareRow, compare_row, final_error, in_image, with_reductions
from verify.cli import main
from verify.load import load_history


def _row(policy: str, vta: int, steps: int = 100, scenario: str = "s") -> CompareRow:
    nan = float("nan")
    return CompareRow("x", scenario, policy, steps, vta, vta, nan, nan, "", "", 0.1, "truth",
                      True, 1.0, 0.1, 0.1, 0.5, 0.3)


def test_reduction_is_against_the_periodic_run_of_the_same_scenario() -> None:
    rows = with_reductions([_row("periodic", 90), _row("certified", 18),
                            _row("self", 40, scenario="other")])
    assert rows[0].reduction == 0.0
    assert abs(rows[1].reduction - 0.8) < 1e-12  # 1 - 18/90, not 1 - 18/100
    assert abs(rows[2].reduction - 0.6) < 1e-12  # no periodic run of "other": per step


def test_row_of_a_recording(recorded_log: Path) -> None:
    inp = load_history(recorded_log).input
    row = compare_row(recorded_log)
    assert row.steps == len(inp.records)
    assert row.vta_calls == sum(r.triggered for r in inp.records)
    err, src = final_error(inp)
    goal = np.asarray(inp.scenario.target.desired_features)
    assert src == "truth" and inp.truth_features is not None
    assert abs(err - float(np.sqrt(np.mean((inp.truth_features[-1] - goal) ** 2)))) < 1e-12
    assert row.in_image_every_step is True


def test_a_true_feature_outside_the_bounds_is_reported(recorded_log: Path) -> None:
    inp = load_history(recorded_log).input
    assert inp.truth_features is not None
    t = inp.truth_features.copy()
    t[5, 0] = inp.scenario.mpc.u_bounds[1] + 1.0
    assert in_image(dataclasses.replace(inp, truth_features=t)) is False
    t[5, 0] = np.nan  # lost: counts as outside
    assert in_image(dataclasses.replace(inp, truth_features=t)) is False


def test_cli_writes_table_json_and_figure(recorded_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    assert main(["compare", str(recorded_log), "-o", str(out)]) == 0
    for name in ("compare.csv", "compare.md", "compare.json", "compare.png"):
        assert (out / name).stat().st_size > 0
    rows = json.loads((out / "compare.json").read_text())
    assert rows[0]["log"] == str(recorded_log) and rows[0]["final_error_source"] == "truth"
    assert "| paper |" in (out / "compare.md").read_text()


def test_cli_missing_log_is_one_line(tmp_path: Path, capsys: object) -> None:
    assert main(["compare", str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "o")]) == 2
