import math

import pytest

from replay.stack.constants import (
    alpha_eps,
    geometric_sum,
    lemma2_bound,
    lipschitz_cE,
    lipschitz_cF,
    lipschitz_cf_known,
    lipschitz_cf_unknown,
    theorem1_xi_bar,
)

# The paper's parameters: dt = 0.1, 0.5 bounds, u_bar = 319, v_bar = 239; ours: lam = 600.
DT, VM, UB, VB, LAM = 0.1, [0.5] * 6, 319.0, 239.0, 600.0


def test_cf_unknown_depth_is_5_sqrt2() -> None:
    # every term of (10) is below 1 (largest: dt Tz / z* = 0.05 / 0.59 = 0.085)
    assert lipschitz_cf_unknown(DT, VM, UB, VB, LAM, 0.59) == pytest.approx(5 * math.sqrt(2))


def test_cf_unknown_depth_large_term() -> None:
    # with z* = 0.01 m the term dt Tz / z* = 5 dominates: C_f = 5 sqrt2 * 5
    assert lipschitz_cf_unknown(DT, VM, UB, VB, LAM, 0.01) == pytest.approx(25 * math.sqrt(2))


def test_cf_known_depth_hand_value() -> None:
    # (11): dt lam Tx / z* = 0.1 * 600 * 0.5 / 0.6 = 50 dominates
    assert lipschitz_cf_known(DT, VM, UB, VB, LAM, 0.6) == pytest.approx(5 * math.sqrt(2) * 50)


def test_cF_hand_value() -> None:
    # (14): 2 sqrt(4 (319^2 + 239^2)) * 1 = 4 sqrt(158882)
    assert lipschitz_cF(4, UB, VB, [1.0]) == pytest.approx(4 * math.sqrt(158882.0))
    assert lipschitz_cF(4, UB, VB, [1.0]) == pytest.approx(1594.40, abs=0.01)


def test_cE_and_alpha_eps() -> None:
    assert lipschitz_cE(30.0, [2.0, 5.0]) == pytest.approx(300.0)
    assert alpha_eps(30.0, [2.0, 5.0]) == pytest.approx(4500.0)


def test_lemma2_bound() -> None:
    assert lemma2_bound(0, 7.0, 2.0) == 0.0
    assert lemma2_bound(1, 7.0, 2.0) == pytest.approx(2.0)
    assert lemma2_bound(3, 7.0, 2.0) == pytest.approx((1 + 7 + 49) * 2.0)
    with pytest.raises(ValueError):
        lemma2_bound(-1, 7.0, 1.0)


def test_geometric_sum() -> None:
    assert geometric_sum(3.0, 0) == 0.0
    assert geometric_sum(3.0, 4) == 40.0


def test_theorem1_hand_value() -> None:
    # (17) with N = 6, m = 1: (a_eps - a_ef) / (C_E C_f^4 (1 + C_f))
    cf, ce, ae, aef = 2.0, 10.0, 1000.0, 400.0
    assert theorem1_xi_bar(1, 6, cf, ce, ae, aef) == pytest.approx(600.0 / (10 * 16 * 3))
    # m = N-2 = 4: C_f^1 * (1+2+4+8+16)
    assert theorem1_xi_bar(4, 6, cf, ce, ae, aef) == pytest.approx(600.0 / (10 * 2 * 31))
    with pytest.raises(ValueError):
        theorem1_xi_bar(5, 6, cf, ce, ae, aef)


def test_theorem1_tiny_for_paper_like_numbers() -> None:
    # PAPER-NOTES: with C_f = 7.07 and P = p I the admissible xi_bar is ~1e-5 eps0
    cf = 5 * math.sqrt(2)
    p, eps0 = 60.0, 35.0
    xi = theorem1_xi_bar(0, 6, cf, lipschitz_cE(eps0, [p]), alpha_eps(eps0, [p]),
                         alpha_eps(eps0, [p]) / 2)
    assert 1e-6 * eps0 < xi < 1e-4 * eps0
