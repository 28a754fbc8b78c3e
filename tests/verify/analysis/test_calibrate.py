"""``stibvs-verify calibrate`` on a real (short) recording: the residual model from its
parts and the tracker's bound by view, their coverage in the header and the JSON, the
single-fit forms on request, and the refusal where a form needs a truth the log lacks."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from replay.config.ximodel import load_xi_model
from verify.analysis.calibrate import fit_logs
from verify.cli import main
from verify.errors import VerifyError
from verify.load import load_history


@pytest.fixture(scope="module")
def periodic_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A periodic PyBullet run of 120 steps at 160 px: enough frames near the goal for a
    bin of the view table."""
    from sim_recorder.record import record
    from tests.conftest import small_scenario

    out = tmp_path_factory.mktemp("calib") / "periodic.mcap"
    record(small_scenario("periodic", steps=120), out)
    return out


def test_calibrate_fits_the_parts_and_the_view_table(
        periodic_log: Path, recorded_log: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "xi.toml"
    assert main(["calibrate", str(periodic_log), "-o", str(out), "--holdout",
                 str(recorded_log), str(periodic_log), "--eps-trk", "view", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    model = load_xi_model(out)
    assert model.residual == "parts" and model.depth_rel > 0.0
    assert model.eps_view and any(x >= 0.0 for x in model.eps_view)
    assert doc["coverage"][str(periodic_log)]["role"] == "training"
    assert doc["coverage"][str(recorded_log)]["role"] == "holdout"
    assert doc["coverage"][str(recorded_log)]["part_depth_inside"] >= 0.0
    row = doc["coverage"][str(periodic_log)]
    for key in ("part_depth_inside", "part_actuation_inside", "part_remainder_inside",
                "tracker_inside"):
        assert 0.0 <= row[key] <= 1.0, key
    assert row["part_depth_inside"] == 1.0 and row["inside"] == 1.0  # its own training log
    text = out.read_text()
    assert "xi_bar(s, V) from its parts" in text and "eps_trk by view" in text
    assert "parts inside: depth" in text


def test_the_single_fit_forms_on_request(recorded_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "xi.toml"
    assert main(["calibrate", str(recorded_log), "-o", str(out), "--residual", "norm",
                 "--eps-trk", "global"]) == 0
    text = out.read_text()
    assert "residual =" not in text and "eps_view" not in text
    assert "--residual=norm --eps-trk=global" in text  # the command in the header


def test_a_form_that_needs_truth_is_refused_without_it(build: Any) -> None:
    inp = dataclasses.replace(build(), truth_features=None)
    with pytest.raises(VerifyError, match=r"run\.mcap: no ground truth .* --residual parts"):
        fit_logs([inp], 0.999, 0.2, residual="parts", names=["run.mcap"])
    with pytest.raises(VerifyError, match=r"--eps-trk view"):
        fit_logs([inp], 0.999, 0.2, eps_trk="view", names=["run.mcap"])
    plain = fit_logs([inp], 0.999, 0.2)  # by the data: the growth fit, one figure
    assert plain.residual == "norm" and not plain.eps_view


def test_coverage_on_a_recording_uses_the_models_own_bounds(recorded_log: Path) -> None:
    from verify.analysis.calibrate import log_coverage

    inp = load_history(recorded_log).input
    model = fit_logs([inp], 0.999, 0.2, eps_trk="view")
    assert model.residual == "parts"
    plain = fit_logs([inp], 0.999, 0.2, residual="norm")
    assert log_coverage(model, inp)["inside"] == 1.0
    assert log_coverage(plain, inp)["inside"] == 1.0


def test_the_xi_model_audit_says_which_part_a_model_breaks(recorded_log: Path) -> None:
    from verify.audits.certificates import audit_xi_model

    inp = load_history(recorded_log).input
    model = fit_logs([inp], 0.999, 0.2)
    fits = audit_xi_model(inp, model)
    assert fits.passed and fits.numbers["depth_inside"] == 1.0
    assert "parts inside: depth 1.0000" in fits.summary
    blind = model.model_copy(update={"depth_rel": 0.0})  # the depths trusted exactly
    broken = audit_xi_model(inp, blind)
    assert broken.numbers["depth_inside"] < 0.5
    assert broken.numbers["actuation_inside"] == 1.0
