"""The audits say the same truth: (7) and the final error on the
ground truth where the log has it, a lost target named with the step each feature left,
the count behind a figure computed from fewer than all steps, "never" instead of -1 and
no ``nan`` in any summary."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from replay.types import StepRecord
from tests.conftest import small_scenario
from verify.audits import paper
from verify.history import AuditInput, make_input

BAD = re.compile(r"\bnan\b|(?<![\w.])-1(?![\w.])|\binf\b", re.IGNORECASE)


def every_text(inp: AuditInput) -> list[str]:
    return [a.summary for a in paper.run_audits(inp).values()] + [
        paper.phase_table(inp).summary]


def _lose(inp: AuditInput, lost_from: int, left: dict[int, int]) -> AuditInput:
    """The target drifts out: true feature i (0-based) moves right by 600 px from step
    ``left[i]``, and the audit tracking loses features 0 and 1 from ``lost_from``."""
    recs: list[StepRecord] = []
    for k, r in enumerate(inp.records):
        assert r.truth is not None
        f = r.truth.features.copy()
        for i, k_left in left.items():
            if k >= k_left:
                f[2 * i] += 600.0
        recs.append(dataclasses.replace(r, truth=dataclasses.replace(r.truth, features=f)))
    feats = inp.audit_features.copy()
    feats[lost_from:, 0:4] = np.nan
    return make_input(inp.scenario, recs, feats, z_star=inp.z_star)


def test_lost_target_is_a_named_failure_on_the_truth(build: Any) -> None:
    inp = _lose(build(steps=20), lost_from=9, left={0: 10, 1: 12})
    res = paper.audit_constraints(inp)
    n = res.numbers
    assert not res.passed
    assert (n["truth_left_image_step_1"], n["truth_left_image_step_2"]) == (10, 12)
    assert math.isnan(n["truth_left_image_step_3"]) and math.isnan(n["lost_step_3"])
    assert (n["lost_step_1"], n["lost_step_2"]) == (9, 9)
    assert n["truth_feature_violations"] == 10 and n["feature_violations"] == 0
    assert n["tracked_steps"] == 9 and n["final_error_step"] == 8
    assert inp.truth_features is not None
    goal = np.asarray(inp.scenario.target.desired_features)
    truth_err = float(np.sqrt(np.mean((inp.truth_features[-1] - goal) ** 2)))
    assert n["final_error_px_truth"] == pytest.approx(truth_err)
    s = res.summary
    assert ("(7) on the ground truth: 10 of 20 step(s) out of the image bounds "
            "(tracked features: 0)") in s
    assert "features 1 (step 10), 2 (step 12) left the image bounds (7) (ground truth)" in s
    assert "the tracker lost features 1 (step 9), 2 (step 9) for good" in s
    assert "tracked: every feature on 9 of 20 steps" in s
    assert f"final error {truth_err:.3g} px RMS (ground truth)" in s
    assert "(tracked) at step 8, the last with every feature" in s
    for text in every_text(inp):
        assert not BAD.search(text), text


def test_never_entered_is_never_not_minus_one(build: Any) -> None:
    inp = build(steps=3, start_scale=1.0)  # far from s*: E is not reached in 3 steps
    res = paper.audit_constraints(inp)
    assert math.isnan(res.numbers["enter_E_step"]) and math.isnan(res.numbers["truth_enter_E_step"])
    assert "never entered E (ground truth)" in res.summary
    ph = paper.phase_table(inp)
    assert math.isnan(ph.numbers["enter_E_step"]) and math.isnan(ph.numbers["converged_reduction"])
    assert ph.summary.endswith("no converged phase; E never entered (audit tracking)")
    for text in every_text(inp):
        assert not BAD.search(text), text


def test_nothing_tracked_says_so(build: Any) -> None:
    inp = build(steps=12)
    lost = make_input(inp.scenario, inp.records, np.full_like(inp.audit_features, np.nan),
                      z_star=inp.z_star)
    res = paper.run_audits(lost)
    assert "tracked: nothing to check" in res["lemma2"].summary
    assert res["assumption"].summary.startswith("(8): no tracked one-step residual to check")
    assert "of 11 ground truth one-step residuals" in res["assumption"].summary
    assert "no final error (tracked): no step with every feature" in res["constraints"].summary
    assert "the tracker lost features 1 (step 0), 2 (step 0), 3 (step 0), 4 (step 0)" \
        in res["constraints"].summary
    for text in every_text(lost):
        assert not BAD.search(text), text


def test_features_only_at_triggers_are_not_a_loss(build: Any) -> None:
    """A real robot's trace: the controller's features at its triggers, NaN between, no
    truth. That is no lost target; the figures say how many steps they come from."""
    inp = build(steps=10)  # triggers at 0, 3, 6, 9
    recs = [dataclasses.replace(r, truth=None) for r in inp.records]
    feats = np.full_like(inp.audit_features, np.nan)
    for k in inp.triggers:
        feats[k] = inp.audit_features[k]
    trace = make_input(inp.scenario, recs, feats, z_star=inp.z_star)
    res = paper.audit_constraints(trace)
    assert res.passed, res.summary
    assert res.numbers["target_lost"] == 0 and "target lost" not in res.summary
    assert "tracked: every feature on 4 of 10 steps" in res.summary
    assert "(7) on the tracked features: 0 of 10 step(s)" in res.summary
    for text in every_text(trace):
        assert not BAD.search(text), text


@pytest.fixture(scope="module")
def pushed_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short closed-loop recording (synthetic plant: rendered frames, blob tracker)
    in which a push carries the target out of the image and the tracker loses it."""
    from replay.plants.registry import make_plant
    from replay.runs.record import record_run

    # the fitted box (0.099): too slow to follow the push back into view
    sc = small_scenario(steps=25).replace(
        disturbance={"push_step": 3, "push_steps": 4, "push_velocity": [2.0, 0.0, 0.0]},
        mpc={"input_set": "realisable", "v_real": [0.0990553155929475] * 6})
    out = tmp_path_factory.mktemp("lost") / "pushed.mcap"
    record_run(sc, out, make_plant("synthetic", sc))
    return out


def test_audit_of_a_run_that_lost_its_target(pushed_log: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from verify.cli import main

    assert main(["audit", "--json", str(pushed_log)]) == 1
    out = json.loads(capsys.readouterr().out)[str(pushed_log)]
    con = out["constraints"]
    assert not con["passed"]
    nums = con["numbers"]
    assert nums["truth_feature_violations"] > 0 and nums["truth_target_lost"] == 1
    assert nums["enter_E_step"] is None and nums["truth_enter_E_step"] is None
    left = [nums[f"truth_left_image_step_{i}"] for i in range(1, 5)]
    assert all(k is not None and 3 < k < 25 for k in left)
    assert "left the image bounds (7) (ground truth)" in con["summary"]
    assert f"(7) on the ground truth: {int(nums['truth_feature_violations'])} of 25" \
        in con["summary"]
    assert f"final error {nums['final_error_px_truth']:.3g} px RMS (ground truth)" \
        in con["summary"]
    texts = [v["summary"] for v in out.values() if isinstance(v, dict) and "summary" in v]
    assert len(texts) == 8  # the registry's seven audits and the phases
    for text in texts:
        assert not BAD.search(text), text


def test_readme_example_and_its_audit(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The documented command on the generated bag kept in
    datasets/logs/, then `stibvs-verify audit` on its trace: sensible figures, no nan or -1."""
    from replay.cli.main import main as replay
    from verify.cli import main as verify

    bag = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "aruco-ros2"
    assert (bag / "aruco-ros2.mcap").is_file(), "the generated bag is not in the repository"
    trace = tmp_path / "trace.mcap"
    assert replay([str(bag), "--tracker", "aruco", "--desired-from-frame", "-1",
                   "--image-topic", "/cam/image/compressed", "-o", str(trace)]) == 0
    table = capsys.readouterr().out
    # 30 steps, 18 of them tracked: the weight rule's R lets self skip (README's output)
    assert "30 (18)" in table and not BAD.search(table.split("note:")[0])
    verify(["audit", "--json", str(trace)])
    out = json.loads(capsys.readouterr().out)[str(trace)]
    con = out["constraints"]
    assert con["numbers"]["final_error_px_tracked"] < 1.0 and con["numbers"]["target_lost"] == 0
    assert "(7) on the tracked features: 0 of 30 step(s)" in con["summary"]
    texts = [v["summary"] for v in out.values() if isinstance(v, dict) and "summary" in v]
    for text in texts:
        assert not BAD.search(text), text
