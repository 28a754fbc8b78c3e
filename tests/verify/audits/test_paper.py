"""Each audit on constructed histories: a clean one passes, a planted fault is caught."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.constants import lemma2_bound
from replay.types import F64, Decision, Plan, TriggerTerms
from verify.audits import paper
from verify.history import AuditInput, make_input


def test_history_properties(build: Any) -> None:
    inp = build(steps=10)
    assert inp.triggers == (0, 3, 6, 9)
    assert inp.intervals == ((0, 3), (3, 3), (6, 3), (9, 3))
    assert inp.commands.shape == (10, 6)
    assert inp.achieved is not None and np.allclose(inp.achieved, inp.commands)
    assert inp.truth_features is not None and inp.truth_features.shape == (10, 8)
    assert inp.truth_depths is not None and inp.truth_depths.shape == (10, 4)


def test_make_input_rejects_bad_shape(build: Any) -> None:
    from verify.errors import VerifyError

    inp = build(steps=5)
    with pytest.raises(VerifyError, match="shape"):
        make_input(inp.scenario, inp.records, np.zeros((4, 8)), z_star=inp.z_star)


def test_clean_history_passes(build: Any) -> None:
    inp = build()
    assert "phases" not in paper.run_audits(inp)  # a table, not an audit
    for name in ("lemma2", "assumption", "constraints"):
        res = paper.run_audits(inp)[name]
        assert res.passed, (name, res.summary)
    res = paper.audit_assumption(inp)
    assert res.numbers["max_residual_px"] < 0.1
    assert res.numbers["recommended_xi_bar_px"] == res.numbers["p99_residual_px"]
    assert res.numbers["tracker_err_p99_px"] == 0.0  # the tracker is exact here
    assert res.numbers["depth_err_p99_px"] == 0.0  # the true depths are z*
    assert res.source == "tracked + ground truth (simulator); inputs: commanded"


def test_assumption_spike_at_step_17(build: Any) -> None:
    res = paper.audit_assumption(build(disturb={17: 40.0}))
    assert not res.passed
    assert res.steps == (17,)
    assert res.numbers["count_over"] == 1
    assert res.numbers["max_residual_px"] == pytest.approx(40.0, abs=0.1)
    assert res.numbers["truth_count_over"] == 1


def test_assumption_tracker_error_is_split_out(build: Any) -> None:
    res = paper.audit_assumption(build(track_offset={20: 5.0}))
    assert set(res.steps) == {19, 20}  # s_20 is off: r_19 and r_20 see it
    assert res.numbers["truth_count_over"] == 0  # the true state was clean
    assert res.numbers["tracker_err_p99_px"] > 1.0


def test_lemma2_violation_in_interval_9(build: Any) -> None:
    inp = build(disturb={9: 5.0})  # enters s_10 = first open-loop step of interval k_i = 9
    res = paper.audit_lemma2(inp)
    assert not res.passed
    assert res.steps == (9,)
    bad = [r for r in res.rows if not r["held"] and r["source"] == "tracked"]
    assert [(r["k_i"], r["j"]) for r in bad] == [(9, 1)]
    assert bad[0]["bound_px"] == lemma2_bound(1, res.numbers["cf"], inp.scenario.trigger.xi_bar)
    assert res.numbers["max_ratio"] > 1.0


def test_lemma2_clean_ratio_small(build: Any) -> None:
    res = paper.audit_lemma2(build())
    assert res.passed and res.numbers["checked"] == 39
    assert res.numbers["max_ratio"] < 0.1


def test_theorem1_paper_xi_bar_not_admissible(build: Any, scenario: Scenario) -> None:
    res = paper.audit_theorem1(build(steps=3))
    assert not res.passed
    assert res.numbers["admissible_m_count"] == 0
    assert len(res.rows) == scenario.mpc.horizon - 1
    tiny = scenario.replace(trigger={"xi_bar": 1e-7})
    assert paper.audit_theorem1(build(sc=tiny, steps=3)).passed


def _fake_terms(n: int, lq: float) -> Any:
    def fn(plan: Plan, sc: Scenario, z: F64) -> TriggerTerms:
        one = (0.0,) * (n - 1)
        return TriggerTerms(d=tuple(range(1, n)), l_q=(lq,) * (n - 1), l_s=one, l_p=one,
                            ce_term=one, rhs=one, margin=(1.0,) * (n - 1),
                            holds=(True,) * (n - 1))

    return fn


def _bump_cost(inp: AuditInput, k: int, by: float) -> AuditInput:
    recs = list(inp.records)
    plan = recs[k].plan
    assert plan is not None
    bumped = dataclasses.replace(plan, cost=plan.cost + by)
    recs[k] = dataclasses.replace(recs[k], plan=bumped)
    return dataclasses.replace(inp, records=tuple(recs))


def test_condition20_decrease_and_planted_increase(build: Any) -> None:
    inp = build(steps=18, d_fn=lambda k, s: 3)
    fn = _fake_terms(inp.scenario.mpc.horizon, 0.0)
    clean = paper.audit_condition19(inp, terms_fn=fn)
    assert clean.passed, clean.summary
    assert clean.numbers["checked"] == 5
    res = paper.audit_condition19(_bump_cost(inp, 9, 1e9), terms_fn=fn)
    assert not res.passed
    assert res.steps == (6,)  # J*(9) - J*(6) > 0 = bound
    assert res.numbers["violations_20_certified"] == 1
    assert res.numbers["violations_20_nominal"] == 0  # cost_nominal was left alone


def test_condition19_recomputed_matches_policy(build: Any) -> None:
    inp = build(steps=15, policy="self")
    res = paper.audit_condition19(inp)
    assert res.numbers["mismatches"] == 0
    assert res.numbers["certified_mismatches"] == 0
    assert res.numbers["triggers"] == len(inp.triggers)
    # tamper with the logged terms of the second trigger: caught as a mismatch
    k = inp.triggers[1]
    recs = list(inp.records)
    dec = recs[k].decision
    assert dec is not None and dec.terms is not None
    terms = dataclasses.replace(dec.terms, margin=tuple(m + 1.0 for m in dec.terms.margin))
    recs[k] = dataclasses.replace(recs[k], decision=dataclasses.replace(dec, terms=terms))
    bad = paper.audit_condition19(dataclasses.replace(inp, records=tuple(recs)))
    assert not bad.passed and k in bad.steps and bad.numbers["mismatches"] == 1


def test_constraints_clean_and_planted(build: Any) -> None:
    inp = build()
    res = paper.audit_constraints(inp)
    assert res.passed
    assert res.numbers["enter_E_step"] >= 0 and res.numbers["stays_E"] == 1
    assert res.numbers["final_error_px_tracked"] < 2.0
    recs = list(inp.records)
    recs[5] = dataclasses.replace(recs[5], command=np.array([0.6, 0, 0, 0, 0, 0]))
    feats = inp.audit_features.copy()
    feats[7, 0] = 400.0
    bad = paper.audit_constraints(
        dataclasses.replace(inp, records=tuple(recs), audit_features=feats))
    assert not bad.passed and bad.steps == (5, 7)
    assert bad.numbers["input_violations"] == 1 and bad.numbers["feature_violations"] == 1


def test_void_guarantee(build: Any) -> None:
    inp = build(steps=12, certified=False, start_scale=0.05)  # (9d) met from the start
    res = paper.audit_void_guarantee(inp)
    assert not res.passed
    assert res.numbers["uncertified_count"] == 4 and res.numbers["void_d_count"] == 0
    assert res.steps == (0, 3, 6, 9)
    ok = paper.audit_void_guarantee(build(steps=12, start_scale=0.05))
    assert ok.passed, ok.summary
    recs = list(inp.records)
    plan = recs[3].plan
    assert plan is not None
    recs[3] = dataclasses.replace(recs[3], plan=dataclasses.replace(plan, terminal_met=False),
                                  decision=Decision(d=3, policy="t", certified=True))
    res = paper.audit_void_guarantee(dataclasses.replace(inp, records=tuple(recs)))
    assert res.numbers["void_d_count"] == 1 and 3 in res.steps


def test_phases(build: Any, scenario: Scenario) -> None:
    eps0 = scenario.trigger.eps0
    s_star = np.asarray(scenario.target.desired_features)

    def d_fn(k: int, s: F64) -> int:
        return 3 if np.linalg.norm(s - s_star) > eps0 else 1

    inp = build(steps=30, d_fn=d_fn)
    res = paper.phase_table(inp)
    k_e = int(res.numbers["enter_E_step"])
    assert 0 < k_e < 30
    # d = 1 from the first trigger inside E: at most the tail of one d = 3 interval
    assert res.numbers["converged_reduction"] <= 2 / res.numbers["converged_steps"]
    assert res.numbers["transient_reduction"] > 0.3
    assert res.numbers["triggers"] == len(inp.triggers)
