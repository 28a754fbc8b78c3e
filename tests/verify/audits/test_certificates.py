"""The certificate audits of a certified run flag a planted violation, and the comparison
counts it under `violations`."""

from __future__ import annotations

from typing import Any

from replay.config.ximodel import XiModel
from verify.analysis.compare import verdict_audits
from verify.audits.certificates import policy_audits

TINY = XiModel(eps_trk=0.01, xi0=0.05, k1=0.0, k2=0.0, width=640)


def _certified(build: Any, scenario: Any, **kw: Any) -> Any:
    sc = scenario.replace(trigger={"policy": "certified"}).model_copy(update={"xi_model": TINY})
    return build(sc=sc, policy="certified", noise_px=0.001, steps=30, start_scale=1.0, **kw)


def test_clean_certified_run_passes(build: Any, scenario: Any) -> None:
    inp = _certified(build, scenario)
    certs = [r.decision.certificate for r in inp.records if r.triggered]
    assert any(c is not None and len(c.beta) > 2 for c in certs)  # some d > 1 certified
    audits = policy_audits(inp)
    assert audits["certificates"].passed and audits["certificates"].numbers["violations"] == 0
    assert audits["xi_model"].passed and audits["xi_model"].numbers["violations"] == 0


def test_planted_disturbance_is_flagged(build: Any, scenario: Any) -> None:
    clean = _certified(build, scenario)
    k_i = next(k for k, d in clean.intervals if d > 2)
    inp = _certified(build, scenario, disturb={k_i: 5.0})  # 5 px >> beta_1 (about 0.06 px)
    audits = policy_audits(inp)
    cert, xi = audits["certificates"], audits["xi_model"]
    assert not cert.passed and cert.numbers["violations"] >= 1
    assert k_i + 1 in cert.steps and f"step {k_i + 1}" in cert.summary
    assert not xi.passed and xi.numbers["violations"] >= 1
    verdict = verdict_audits(inp)
    assert not verdict["certificates"].passed
    assert "lemma2" not in verdict and "constraints" in verdict  # the certified verdict


def test_push_reaction_counts_the_blind_steps(build: Any, scenario: Any) -> None:
    from verify.analysis.compare import push_reaction
    from verify.audits.paper import run_audits

    sc = scenario.replace(disturbance={"push_step": 10, "push_steps": 1})
    inp = build(sc=sc, d_fn=lambda k, s: 4, disturb={10: 20.0}, steps=24)  # triggers 0, 4, 8, 12
    audits = run_audits(inp)
    k_p, after, flagged = push_reaction(inp, audits)
    assert (k_p, after) == (10, 2)
    assert "assumption" in flagged.split()  # the 20 px residual at step 10 > xi_bar
    assert push_reaction(build(steps=24), run_audits(build(steps=24)))[:2] == (-1, -1)


def _rest_hold_run(scenario: Any, z_star: Any, drift_px: float) -> Any:
    """One rest hold of 9 steps 2 px from s* (bound 2 + eps_hold), the features moving
    ``drift_px`` a step along the first coordinate."""
    import numpy as np

    from replay.types import Applied, Certificate, Decision, StepRecord, Truth
    from tests.verify.conftest import make_plan
    from verify.history import make_input

    s0 = np.asarray(scenario.target.desired_features) + 2.0 / np.sqrt(8)
    plan = make_plan(scenario, z_star, s0, 1.0)
    cert = Certificate(phase="rest", bound="eps_hold", error_px=2.0, eps_trk=0.1,
                       beta=(0.1,) * 10, cf=(1.0,) * 9, xi=(0.0,) * 9,
                       eps_hold=2.0 + scenario.trigger.eps_hold)
    dec = Decision(d=9, policy="certified", certified=True, hold=True, certificate=cert)
    recs, feats = [], []
    for k in range(10):
        s = s0 + np.eye(8)[0] * drift_px * k
        first = {"measured": s0.copy(), "depths": z_star.copy(), "plan": plan,
                 "decision": dec} if k == 0 else {}
        recs.append(StepRecord(k=k, t_ns=k * 100_000_000, triggered=k == 0,
                               command=np.zeros(6), applied=Applied(achieved=np.zeros(6)),
                               truth=Truth(features=s, depths=z_star.copy(), t_wc=np.eye(4),
                                           t_wt=np.eye(4)), **first))  # type: ignore[arg-type]
        feats.append(s)
    return make_input(scenario, recs, np.array(feats), meta={"origin": "test"}, z_star=z_star)


def test_a_rest_hold_is_held_to_the_bound_it_certified(scenario: Any, z_star: Any) -> None:
    from verify.audits.certificates import audit_hold

    still = audit_hold(_rest_hold_run(scenario, z_star, 0.0))
    assert still.passed and still.numbers["rest_holds"] == 1
    assert still.numbers["max_error_px"] > scenario.trigger.eps_hold  # 2 px: not s*'s bound
    assert "rest hold" in still.summary
    moved = audit_hold(_rest_hold_run(scenario, z_star, 0.2))  # 1.8 px further by step 9
    assert not moved.passed and moved.numbers["violations"] >= 1
