import math
from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.errors import ConfigError
from replay.stack.scene import build_scene
from replay.stack.trigger import TriggerPolicy, readings, theory, trigger_terms
from replay.types import Plan, TriggerTerms

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def _plan(err_norm: float, v: float = 0.0, n_h: int = 6) -> Plan:
    """A plan whose every predicted error has norm ``err_norm`` (along u1) and inputs v."""
    sc = load_scenario(PAPER)
    s_star = np.asarray(sc.target.desired_features)
    states = np.tile(s_star, (n_h + 1, 1))
    states[:, 0] += err_norm
    inputs = np.full((n_h, 6), v)
    return Plan(inputs, states, 0.0, 0.0, True, "ok", 1, 0.0, 0.0, False, False, 0.0)


def _sc(**trig: object):  # type: ignore[no-untyped-def]
    return load_scenario(PAPER).replace(trigger=trig)


def test_each_term_of_19_by_hand_squared() -> None:
    sc = _sc(norm="squared", B=0.5)
    z = build_scene(sc).z_star
    th = theory(sc, z)
    a, v = 100.0, 0.1
    t = trigger_terms(_plan(a, v), sc, z)
    n_h, xi = 6, sc.trigger.xi_bar
    for i, d in enumerate(t.d):
        m = d - 1
        ls = th.c_big_f * sum(th.cf**k for k in range(n_h - m - 1)) * xi
        lp = th.max_pr * (n_h - 1 - m) * (a * a + 6 * v * v)  # j = m+1 .. N-1
        lq = th.min_qr * (m + 1) * a * a  # j = 0 .. m
        ce = th.c_e * th.cf ** (n_h - d) * xi
        rhs = ce + ls + (1 / 0.5 - 1) * (ls + lp + th.max_p * sc.trigger.eps0**2)
        assert t.l_s[i] == pytest.approx(ls)
        assert t.l_p[i] == pytest.approx(lp)
        assert t.l_q[i] == pytest.approx(lq)
        assert t.ce_term[i] == pytest.approx(ce)
        assert t.rhs[i] == pytest.approx(rhs)
        assert t.margin[i] == pytest.approx(0.5 * lq - rhs)


def test_literal_norm_terms() -> None:
    sc = _sc(norm="literal")
    z = build_scene(sc).z_star
    th = theory(sc, z)
    t = trigger_terms(_plan(50.0, 0.2), sc, z)
    assert t.l_q[2] == pytest.approx(th.min_qr * 3 * 50.0)
    assert t.l_p[2] == pytest.approx(th.max_pr * 3 * math.sqrt(2500 + 6 * 0.04))  # j = 3, 4, 5)


def test_paper_constants() -> None:
    sc = load_scenario(PAPER).replace(mpc={"depth": "unknown"})
    th = theory(sc, build_scene(sc).z_star)
    assert th.cf == pytest.approx(5 * math.sqrt(2))
    # estimated depths vary like measured ones: C_f of (11), the known-depth case
    est = theory(sc.replace(mpc={"depth": "estimated"}), build_scene(sc).z_star)
    assert est.cf == theory(sc.replace(mpc={"depth": "known"}), build_scene(sc).z_star).cf
    assert th.min_qr == 1.0 and th.max_pr == sc.mpc.r_trans


def _threshold(sc, d: int) -> float:  # type: ignore[no-untyped-def]
    """The error norm at which (19) is exactly tight at d (squared norm, B = 1, v = 0)."""
    z = build_scene(sc).z_star
    t = trigger_terms(_plan(1.0), sc, z)
    i = d - 1
    return math.sqrt(t.rhs[i] / (sc.trigger.sigma * t.l_q[i]))


def test_known_margin_gives_known_d() -> None:
    sc = _sc(norm="squared")
    z = build_scene(sc).z_star
    # (19) at d = 5 needs a >= a5, at d = 4 a >= a4 > a5 (monotone in d)
    a5, a4 = _threshold(sc, 5), _threshold(sc, 4)
    assert a4 > a5
    a = (a4 + a5) / 2
    pol = TriggerPolicy("self", sc, z)
    dec = pol.decide(_plan(a))
    assert dec.d == 5 and dec.certified and dec.d_largest == 5
    assert dec.d_first == 1  # (19) fails at d = 1: the first-failure reading stops at once
    first = TriggerPolicy("self-first", sc, z).decide(_plan(a))
    assert first.d == 1 and not first.certified
    low = pol.decide(_plan(a5 * 0.99))
    assert low.d == 1 and not low.certified
    assert TriggerPolicy("periodic", sc, z).decide(_plan(a)).d == 1
    fixed = TriggerPolicy("fixed:3", sc, z).decide(_plan(a))
    assert fixed.d == 3 and not fixed.certified


def test_readings() -> None:
    def terms(h: tuple[bool, ...]) -> TriggerTerms:
        z = tuple(0.0 for _ in h)
        return TriggerTerms(tuple(range(1, len(h) + 1)), z, z, z, z, z, z, h)

    assert readings(terms((True, True, False, True, False))) == (4, 2)
    assert readings(terms((False, False, False, False, False))) == (1, 1)
    assert readings(terms((False, True, True, True, True))) == (5, 1)


def test_fixed_k_out_of_range() -> None:
    sc = load_scenario(PAPER)
    with pytest.raises(ConfigError, match="K must be in"):
        TriggerPolicy("fixed:9", sc, build_scene(sc).z_star)


def test_scaled_model_note_only_for_a_tube_policy_at_another_width() -> None:
    from replay.config.scenario import scaled
    from replay.stack.trigger import scaled_model_note

    sc = load_scenario(PAPER).replace(trigger={"policy": "certified"})
    assert sc.xi_model is not None and sc.xi_model.width == 640
    assert scaled_model_note(sc) is None  # the model's own width
    note = scaled_model_note(scaled(sc, 320))
    assert note is not None and "640 px" in note and "320 px" in note and "x0.5" in note
    assert scaled_model_note(scaled(sc.replace(trigger={"policy": "event"}), 320)) is not None
    assert scaled_model_note(scaled(sc.replace(trigger={"policy": "self"}), 320)) is None


def _literal_terms(plan: Plan, sc, z: np.ndarray) -> tuple[tuple[float, ...], ...]:  # type: ignore[no-untyped-def]
    """The terms of (19) as the formula reads, one sum per candidate d."""
    th, t = theory(sc, z), sc.trigger
    n_h = plan.inputs.shape[0]
    err = plan.states - np.asarray(sc.target.desired_features)

    def nu(x: np.ndarray) -> float:
        n = math.sqrt(float(x.dot(x)))
        return n * n if t.norm == "squared" else n

    out = []
    for d in range(1, n_h):
        m = d - 1
        l_s = th.c_big_f * float(sum(th.cf**i for i in range(n_h - m - 1))) * t.xi_bar
        l_p = th.max_pr * sum(nu(np.concatenate([err[j], plan.inputs[j]]))
                              for j in range(m + 1, n_h))
        l_q = th.min_qr * sum(nu(err[j]) for j in range(m + 1))
        ce = th.c_e * th.cf ** (n_h - d) * t.xi_bar
        rhs = ce + l_s + (1.0 / t.B - 1.0) * (l_s + l_p + th.max_p * t.eps0**2)
        out.append((l_q, l_s, l_p, ce, rhs, t.sigma * l_q - rhs))
    return tuple(zip(*out, strict=True))


@pytest.mark.parametrize("norm", ["squared", "literal"])
def test_the_terms_are_the_formulas_bits(norm: str) -> None:
    """On the reference log's plans and on random ones: every term, bit for bit."""
    from replay.log import open_log

    sc = _sc(norm=norm)
    z = build_scene(sc).z_star
    ref = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-352.mcap"
    plans = [st.record.plan for st in open_log(ref).iter_steps() if st.record.plan is not None]
    rng = np.random.default_rng(4)
    for _ in range(50):
        p = plans[0]
        plans.append(Plan(rng.normal(0, 0.3, p.inputs.shape), rng.normal(0, 80, p.states.shape),
                          0.0, 0.0, True, "ok", 1, 0.0, 0.0, False, False, 0.0))
    assert len(plans) > 60
    for plan in plans:
        t = trigger_terms(plan, sc, z)
        assert (t.l_q, t.l_s, t.l_p, t.ce_term, t.rhs, t.margin) == _literal_terms(plan, sc, z)
