"""The certified policy's bounds: C_f along the plan, Lemma 2 (tight), calibration, the
d rule at each of its conditions, the xi model file."""

import math
from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.config.ximodel import XiModel, load_xi_model, save_xi_model, xi_model_from_dict
from replay.errors import ConfigError
from replay.stack.calibrate import coverage, fit_envelope, fit_from_growth, fit_from_truth
from replay.stack.certify import (
    certify_approach,
    certify_hold,
    lemma2_step,
    lipschitz_cf_along_plan,
    tube,
)
from replay.stack.scene import build_scene
from replay.stack.trigger import TriggerPolicy, theory, trigger_terms
from replay.types import Plan

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"
LAM, DT = 600.0, 0.1


def _f(s: np.ndarray, v: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(5) for many states at once, written from (2) independently of replay.model."""
    u, w = s[:, 0::2], s[:, 1::2]
    tx, ty, tz, wx, wy, wz = v
    du = -LAM / z * tx + u / z * tz + u * w / LAM * wx - (LAM**2 + u * u) / LAM * wy + w * wz
    dv = -LAM / z * ty + w / z * tz + (LAM**2 + w * w) / LAM * wx - u * w / LAM * wy - u * wz
    out = s.copy()
    out[:, 0::2] += DT * du
    out[:, 1::2] += DT * dv
    return out


def test_cf_bound_against_finite_differences() -> None:
    sc = load_scenario(PAPER)
    z = np.asarray(build_scene(sc).z_star)
    rng = np.random.default_rng(0)
    centres = [np.asarray(sc.target.initial_features), np.asarray(sc.target.desired_features)]
    alt = np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    inputs = [np.full(6, 0.5), alt, rng.uniform(-0.5, 0.5, 6)]
    h, radius = 1e-4, 20.0
    for c in centres:
        for v in inputs:
            bound = lipschitz_cf_along_plan(c, v, z, LAM, DT, radius)
            d = rng.standard_normal((10_000, 8))
            rad = radius * rng.uniform(0, 1, (10_000, 1)) ** (1 / 8)  # uniform in the ball
            d *= rad / np.linalg.norm(d, axis=1, keepdims=True)
            pts = c + d
            jac = np.empty((pts.shape[0], 8, 8))
            for i in range(8):
                e = np.zeros(8)
                e[i] = h
                jac[:, :, i] = (_f(pts + e, v, z) - _f(pts - e, v, z)) / (2 * h)
            samples = np.linalg.norm(jac, ord=2, axis=(1, 2))
            assert bound >= samples.max() - 1e-9
            assert bound <= 2.0 * samples.max()
    assert lipschitz_cf_along_plan(centres[0], np.zeros(6), z, LAM, DT, 50.0) == 1.0


def test_lemma2_recursion_by_hand() -> None:
    assert lemma2_step(0.5, 1.2, 0.1) == pytest.approx(0.7)
    model = XiModel(eps_trk=0.5, xi0=0.1, k1=1.0, k2=0.0, width=640)
    sc = load_scenario(PAPER)
    z = np.asarray(build_scene(sc).z_star)
    s = np.tile(np.asarray(sc.target.desired_features), (4, 1))
    tb = tube(s, np.zeros((3, 6)), z, LAM, DT, model, 0.5)  # V = 0: C_f = 1, xi = xi0
    assert tb.beta == pytest.approx((0.5, 0.6, 0.7, 0.8)) and tb.cf == (1.0, 1.0, 1.0)
    v = np.zeros((1, 6))
    v[0, 2] = 0.3  # Tz only: blocks (1 + dt Tz / z) I, C_f = 1 + dt Tz / z exactly
    tb = tube(s[:2], v, z, LAM, DT, model, 0.5)
    cf = 1 + DT * 0.3 / z.min()
    assert tb.cf[0] == pytest.approx(cf) and tb.beta[1] == pytest.approx(cf * 0.5 + 0.1 + 0.3)


def _known(v: np.ndarray) -> np.ndarray:
    return 0.01 + 2.0 * v + 50.0 * v * v


def test_calibration_writes_no_negative_zero() -> None:
    # three bins whose envelope has no linear term: the LP's k1 came out as -0.0, which the
    # model file and `stibvs-verify calibrate` printed as "-0 |V|"
    v = np.array([0.003, 1.1563, 1.3798])
    x0, k1, k2 = fit_envelope(v, np.array([0.9761, 90.1149, 106.671]), 1.0)
    assert [math.copysign(1.0, c) for c in (x0, k1, k2)] == [1.0, 1.0, 1.0]
    assert k1 == 0.0 and x0 == pytest.approx(0.9761, rel=1e-6)


def test_calibration_on_synthetic_residuals() -> None:
    rng = np.random.default_rng(1)
    v = 10 ** rng.uniform(-4, 0, 20_000)
    r = _known(v) * rng.uniform(0, 1, v.size) ** 0.2  # below the known envelope, dense near it
    x0, k1, k2 = fit_envelope(v, r, 1.0)
    fitted = XiModel(eps_trk=0.0, xi0=x0, k1=k1, k2=k2, width=640)
    v2 = 10 ** rng.uniform(-4, 0, 20_000)
    r2 = _known(v2) * rng.uniform(0, 1, v2.size) ** 0.2
    res = np.zeros((v2.size, 8))
    res[:, 0] = r2
    cov = coverage(np.array([fitted.xi_bar(float(x)) for x in v2]), res)
    assert cov.inside >= 0.99 and cov.worst_excess_px < 0.05 * _known(1.0)
    for vv in (1e-3, 0.1, 1.0):  # conservative, within the bins' width (<= 3x in ||V||)
        known = float(_known(np.array(vv)))
        assert 0.97 * known <= fitted.xi_bar(vv) <= 3.0 * float(_known(np.array(3 * vv)))


def test_truth_and_growth_calibration() -> None:
    rng = np.random.default_rng(2)
    n, sigma, drift = 4000, 0.01, 0.01
    truth = np.cumsum(np.full((n, 8), drift / np.sqrt(8)), axis=0)  # V = 0: drift only
    tracked = truth + rng.normal(0, sigma, (n, 8))
    cmds, z = np.zeros((n, 6)), np.full((n, 4), 0.6)
    m = fit_from_truth(tracked, truth, cmds, z, LAM, DT, 640, quantile=0.99, margin=0.0)
    noise99 = np.quantile(np.linalg.norm(tracked - truth, axis=1), 0.99)
    assert m.eps_trk == pytest.approx(noise99, rel=0.02) and m.xi0 == pytest.approx(drift, rel=0.02)
    g = fit_from_growth(tracked, cmds, z, LAM, DT, 640, quantile=0.5, margin=0.0, j_max=20)
    assert g.source == "growth"
    # an estimate: the line through sqrt(c^2 + (b j)^2) lowers the intercept
    assert g.eps_trk == pytest.approx(np.median(np.linalg.norm(tracked - truth, axis=1)), rel=0.5)
    assert drift <= g.xi0 <= 2.5 * drift  # conservative here


# --- the d rule ---------------------------------------------------------------------


def _setup(**trig: object):  # type: ignore[no-untyped-def]
    sc = load_scenario(PAPER).replace(trigger={"policy": "certified", "approach": "decrease",
                                               **trig})
    z = np.asarray(build_scene(sc).z_star)
    th = theory(sc, z)
    return sc, z, (th.c_big_f, th.c_e, th.max_p)


def _plan(states: np.ndarray) -> Plan:
    return Plan(np.zeros((6, 6)), states, 0.0, 0.0, True, "ok", 1, 0.0, 0.0, False, False, 0.0)


def _far(sc) -> np.ndarray:  # type: ignore[no-untyped-def]
    s = np.tile(np.asarray(sc.target.desired_features), (7, 1))
    s[:, 0::2] += 150.0  # far from the goal, inside the image
    return s


def test_d_rule_horizon_image_decrease() -> None:
    sc, z, consts = _setup()
    tiny = XiModel(eps_trk=0.01, xi0=0.01, k1=0.0, k2=0.0, width=640)
    states = _far(sc)
    v = certify_approach(_plan(states), sc, z, trigger_terms(_plan(states), sc, z), tiny, consts)
    assert (v.d, v.certified, v.certificate.bound) == (5, True, "horizon")
    states[3, 0] = sc.mpc.u_bounds[1] - 0.01  # the tube (beta_3 = 0.04) leaves the image at j = 3
    v = certify_approach(_plan(states), sc, z, trigger_terms(_plan(states), sc, z), tiny, consts)
    assert (v.d, v.certified, v.certificate.bound) == (2, True, "image")
    assert v.certificate.image_slack[-1] >= 0
    states = _far(sc)
    states[2:] = np.asarray(sc.target.desired_features)  # L_Q stops growing after j = 1
    big = tiny.model_copy(update={"xi0": 25.0})  # beta grows 25 px a step: (19) fails at d = 4
    terms = trigger_terms(_plan(states), sc, z)
    v = certify_approach(_plan(states), sc, z, terms, big, consts)
    m = v.certificate.margin
    assert (v.d, v.certified, v.certificate.bound) == (3, True, "decrease")
    assert m[v.d - 1] >= 0 and all(x < 0 for x in m[v.d:])
    hopeless = tiny.model_copy(update={"xi0": 1e4})
    v = certify_approach(_plan(states), sc, z, terms, hopeless, consts)
    assert (v.d, v.certified, v.certificate.bound) == (1, False, "none")


def test_d_rule_hold_and_d_max() -> None:
    sc, _, _ = _setup(eps_goal=0.25, eps_hold=1.0, d_max=50)
    model = XiModel(eps_trk=2.0, xi0=2**-7, k1=1.0, k2=0.0, width=640, eps_trk_goal=0.5,
                    goal_radius=2.0)
    states = np.tile(np.asarray(sc.target.desired_features), (7, 1))
    states[0, 0] += 0.125  # ||e|| = 0.125 px
    v = certify_hold(_plan(states), sc, model)
    assert v is not None and v.hold and v.certificate.bound == "eps_hold"
    assert v.d == 48  # 0.125 + 0.5 + 48 / 128 = 1.0 <= eps_hold (beta_0 = eps_trk_goal)
    assert v.certificate.error_px + v.certificate.beta[-1] <= 1.0 + 1e-12
    sc2, _, _ = _setup(eps_goal=0.25, eps_hold=1.0, d_max=20)
    v = certify_hold(_plan(states), sc2, model)
    assert v is not None and (v.d, v.certificate.bound) == (20, "d_max")
    states[0, 0] += 0.3  # ||e|| = 0.425 > eps_goal: no hold
    assert certify_hold(_plan(states), sc, model) is None


def test_policy_needs_a_model_and_hash(tmp_path: Path) -> None:
    sc = load_scenario(PAPER)
    assert sc.xi_model is not None  # the paper scenario names datasets/xi-models/paper.toml
    bare = sc.model_copy(update={"xi_model": None}).replace(trigger={"policy": "certified"})
    with pytest.raises(ConfigError, match="needs an xi model"):
        TriggerPolicy("certified", bare, build_scene(bare).z_star)
    # the certified keys enter the hash only for the certified policy
    assert sc.replace(trigger={"eps_hold": 2.0}).controller_hash() == sc.controller_hash()
    cert = sc.replace(trigger={"policy": "certified"})
    assert cert.replace(trigger={"eps_hold": 2.0}).controller_hash() != cert.controller_hash()


def test_xi_model_file(tmp_path: Path) -> None:
    m = XiModel(eps_trk=0.5, xi0=0.01, k1=1.0, k2=2.0, width=640)
    p = save_xi_model(m, tmp_path / "xi.toml", header="made by a test")
    assert load_xi_model(p) == m
    with pytest.raises(ConfigError, match="exists"):
        save_xi_model(m, p)
    with pytest.raises(ConfigError, match="'k1' = -1 is out of range"):
        xi_model_from_dict({**m.to_dict(), "k1": -1}, "x.toml")
    with pytest.raises(ConfigError, match="unknown key 'foo'"):
        xi_model_from_dict({**m.to_dict(), "foo": 1}, "x.toml")
    assert m.scaled(320).xi_bar(0.5) == pytest.approx(m.xi_bar(0.5) / 2)


def test_cost_lipschitz_bounds_the_quadratic_cost_over_the_ball() -> None:
    """``w (2 ||e|| + r)`` bounds ``|w||e + delta||^2 - w||e||^2| / ||delta||`` for every
    ``||delta|| <= r`` (10 000 random cases) and is reached along ``e``."""
    from replay.stack.certify import cost_lipschitz

    rng = np.random.default_rng(5)
    for _ in range(10_000):
        e = rng.normal(0, rng.choice([0.1, 3.0, 50.0]), 8)
        r = float(rng.uniform(0.0, 20.0))
        w = float(rng.uniform(0.1, 100.0))
        d = rng.normal(0, 1, 8)
        d *= rng.uniform(1e-6, r) / np.linalg.norm(d)
        change = abs(w * (e + d).dot(e + d) - w * e.dot(e))
        assert change <= cost_lipschitz(float(np.linalg.norm(e)), r, w) * np.linalg.norm(d) + 1e-9
    e = np.array([3.0, 4.0, 0, 0, 0, 0, 0, 0])
    d = e / 5.0 * 2.0  # along e, ||d|| = r = 2: the bound is exact
    assert abs((e + d).dot(e + d) - e.dot(e)) == pytest.approx(cost_lipschitz(5.0, 2.0, 1.0) * 2.0)


def test_decrease_margin_by_hand_with_the_local_cost_constants() -> None:
    """One d of the tight (19) with squared norms, from its definition: the tail's stage
    costs bounded by q (2 ||e_j|| + gamma) gamma, the terminal one by p (2 ||e_N|| + gamma)
    gamma; the gammas at V = 0 stay beta_d + eps_next (C_f = 1): the tube at k_i + d plus
    the error of the measurement the next plan starts from."""
    from replay.stack.certify import decrease_margins

    sc, z, consts = _setup()
    states = _far(sc)
    plan = _plan(states)  # inputs zero: C_f = 1 along the tail
    terms = trigger_terms(plan, sc, z)
    beta = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)
    m = decrease_margins(plan, sc, z, terms, beta, *consts, eps_next=0.25)
    e = float(np.linalg.norm(states[0] - np.asarray(sc.target.desired_features)))  # 300 px
    q, p, n_h, t = sc.mpc.q, sc.mpc.p, 6, sc.trigger
    for d in range(1, n_h):
        g = beta[d] + 0.25
        l_s = (n_h - d) * q * (2 * e + g) * g
        ce = p * (2 * e + g) * g
        rhs = ce + l_s + (1 / t.B - 1) * (l_s + terms.l_p[d - 1] + consts[2] * t.eps0**2)
        assert m[d - 1] == pytest.approx(t.sigma * terms.l_q[d - 1] - rhs, rel=1e-12)


def test_rk4_cf_bound_against_sampled_ratios() -> None:
    """C_f of the realised rollout's step bounds ``||phi(a) - phi(b)|| / ||a - b||`` over
    the ball for sampled pairs (the step as the rollout takes it: the depths' schedule from
    each start), is 1 at V = 0 with no radius, and is not far above the largest sample."""
    from replay.stack.certify import lipschitz_cf_rk4
    from replay.stack.model import depth_rate, realised_step

    rng = np.random.default_rng(5)
    sc = load_scenario(PAPER)
    z = np.asarray(build_scene(sc).z_star)
    s_hat = np.asarray(sc.target.initial_features, dtype=float)
    assert lipschitz_cf_rk4(s_hat, np.zeros(6), z, z, LAM, DT, 0.0) == 1.0
    for _ in range(20):
        v = rng.uniform(-0.3, 0.3, 6)
        radius = float(rng.uniform(0.5, 20.0))
        z1 = z + DT * depth_rate(s_hat, z, v, LAM)
        bound = lipschitz_cf_rk4(s_hat, v, z, z1, LAM, DT, radius)
        worst = 0.0
        for _ in range(200):
            a = s_hat + rng.normal(size=8) * radius / 3.0
            b = a + rng.normal(size=8) * 1e-3
            if max(np.linalg.norm(a - s_hat), np.linalg.norm(b - s_hat)) > radius:
                continue  # both in the ball
            pa, pb = realised_step(a, z, v, LAM, DT)[0], realised_step(b, z, v, LAM, DT)[0]
            worst = max(worst, float(np.linalg.norm(pa - pb) / np.linalg.norm(a - b)))
        assert worst <= bound < worst * 1.5 + 0.1, (worst, bound)
