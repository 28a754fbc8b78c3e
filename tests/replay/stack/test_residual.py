"""The residual model's parts and the tracker's bound by view (replay.stack.residual): each
part bounds what it claims to, over the ball it is taken on; the view table's lookup."""

import numpy as np
import pytest

from replay.config.ximodel import XiModel, xi_model_from_dict
from replay.errors import ConfigError
from replay.stack.model import interaction_matrix, realised_step
from replay.stack.residual import (
    actuation_term,
    depth_term,
    tracker_bound,
    view_figures,
    xi_bound,
)

LAM, DT = 554.0, 0.1
BOUNDS = ((-300.0, 300.0), (-220.0, 220.0))
PARTS = XiModel(eps_trk=0.4, xi0=1e-4, k1=0.0, k2=0.02, width=640, residual="parts",
                depth_rel=0.01, twist_error=(0.0, 0.05, 0.0))


def _state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = rng.uniform(-200.0, 200.0, 8)
    z = rng.uniform(0.5, 1.5, 4)
    v = rng.uniform(-0.25, 0.25, 6)
    return s, z, v


def test_the_depth_term_bounds_the_step_of_a_depth_error() -> None:
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(300):
        s, z, v = _state(rng)
        z_true = z / (1.0 + rng.uniform(-0.01, 0.01, 4))  # |z / z_true - 1| <= 0.01
        moved = (interaction_matrix(s, z_true, LAM) - interaction_matrix(s, z, LAM)) @ v
        bound = depth_term(s, v, z, LAM, DT, 0.01)
        ratios.append(DT * np.linalg.norm(moved) / bound)
    assert max(ratios) <= 1.0 + 1e-12
    assert max(ratios) > 0.5  # not a loose bound: the worst case comes close


def test_the_parts_hold_over_their_ball() -> None:
    rng = np.random.default_rng(4)
    for _ in range(100):
        s, z, v = _state(rng)
        radius = rng.uniform(0.0, 20.0)
        d_ball = depth_term(s, v, z, LAM, DT, 0.01, radius)
        s_ball = actuation_term(s, z, LAM, DT, 0.05 * np.linalg.norm(v), radius)
        for _ in range(20):
            step = rng.normal(size=8)
            sp = s + step / np.linalg.norm(step) * radius * rng.uniform() ** 0.125
            assert depth_term(sp, v, z, LAM, DT, 0.01) <= d_ball * (1 + 1e-12)
            dv = rng.normal(size=6)
            dv *= 0.05 * np.linalg.norm(v) / np.linalg.norm(dv)  # ||V' - V|| = 0.05 ||V||
            moved = DT * np.linalg.norm(interaction_matrix(sp, z, LAM) @ dv)
            assert moved <= s_ball * (1 + 1e-12)


def test_xi_bound_is_the_sum_of_the_parts_and_the_norm_form_its_fit() -> None:
    rng = np.random.default_rng(5)
    s, z, v = _state(rng)
    vn = float(np.linalg.norm(v))
    want = (PARTS.xi_bar(vn) + depth_term(s, v, z, LAM, DT, 0.01)
            + actuation_term(s, z, LAM, DT, 0.05 * vn))
    assert xi_bound(PARTS, s, v, z, LAM, DT) == pytest.approx(want, rel=1e-12)
    norm = PARTS.model_copy(update={"residual": "norm"})
    assert xi_bound(norm, s, v, z, LAM, DT, radius=5.0) == norm.xi_bar(vn)
    assert xi_bound(PARTS, s, np.zeros(6), z, LAM, DT, 5.0) == PARTS.xi0  # at rest


def test_a_depth_error_within_depth_rel_stays_inside_xi_bound_on_the_rollout_step() -> None:
    rng = np.random.default_rng(6)
    worst = 0.0
    for _ in range(200):
        s, z, v = _state(rng)
        v *= 0.5
        z_true = z / (1.0 + rng.uniform(-0.01, 0.01, 4))
        r = realised_step(s, z_true, v, LAM, DT)[0] - realised_step(s, z, v, LAM, DT)[0]
        model = PARTS.model_copy(update={"twist_error": (), "xi0": 0.0, "k2": 0.0})
        worst = max(worst, float(np.linalg.norm(r)) / xi_bound(model, s, v, z, LAM, DT))
    assert worst <= 1.05  # first order in dt: the remainder takes the rest
    assert worst > 0.5


def _viewed() -> XiModel:
    return PARTS.model_copy(update={"view_border": (0.0, 40.0, 80.0), "view_size": (0.0, 45.0),
                                    "eps_view": (0.9, -1.0, 0.5, 0.45, 0.3, 0.2),
                                    "eps_trk_goal": 0.1, "goal_radius": 0.25})


def test_the_tracker_bound_by_view() -> None:
    m = _viewed()
    s_star = np.array([-50.0, -50, 50, -50, 50, 50, -50, 50])  # size 70.7 px
    far = s_star * 0.5  # size 35 px, border 195 px
    assert view_figures(far, *BOUNDS) == pytest.approx((195.0, np.sqrt(2) * 25.0))
    assert tracker_bound(m, far, s_star, BOUNDS) == 0.3  # border bin 2, size bin 0
    assert tracker_bound(m, s_star + 0.05, s_star, BOUNDS) == 0.1  # near the goal
    assert tracker_bound(m, s_star + 0.1, s_star, BOUNDS) == 0.2  # 0.28 px off: its view
    near_edge = s_star + np.array([235.0, 0] * 4)  # 15 px from the right bound, 70 px
    assert tracker_bound(m, near_edge, s_star, BOUNDS) == 0.9 == m.tracker_bound_max
    small_edge = far + np.array([250.0, 0] * 4)  # 25 px from it, 35 px: a bin without data
    assert tracker_bound(m, small_edge, s_star, BOUNDS) == m.tracker_bound_max
    plain = PARTS.model_copy(update={"eps_trk_goal": 0.1, "goal_radius": 0.25})
    assert tracker_bound(plain, near_edge, s_star, BOUNDS) == 0.4


def test_the_view_table_scales_and_keeps_digests_of_models_without_it() -> None:
    m = _viewed().scaled(320)
    assert m.view_border == (0.0, 20.0, 40.0) and m.eps_view[:2] == (0.45, -1.0)
    base = XiModel(eps_trk=0.4, xi0=1e-4, k1=0.1, k2=0.0, width=640)
    assert "eps_view" not in base.to_dict() and "residual" not in base.to_dict()
    again = xi_model_from_dict(_viewed().to_dict(), "x.toml")
    assert again == _viewed() and again.digest() == _viewed().digest()


@pytest.mark.parametrize(("update", "fault"), [
    ({"eps_view": (0.1, 0.2)}, "must hold len"),
    ({"view_size": (45.0, 0.0)}, "must be increasing"),
    ({"residual": "sum"}, "residual"),
    ({"depth_rel": -0.1}, "depth_rel"),
    ({"twist_error": (0.1, 0.2)}, "twist_error"),
])
def test_a_malformed_view_table_or_residual_form_is_refused(update: dict[str, object],
                                                            fault: str) -> None:
    d = {**_viewed().to_dict(), **{k: list(v) if isinstance(v, tuple) else v
                                   for k, v in update.items()}}
    with pytest.raises(ConfigError, match=fault):
        xi_model_from_dict(d, "bad.toml")


def test_a_robot_that_moves_unasked_has_an_actuation_term_at_rest() -> None:
    s, z, _ = _state(np.random.default_rng(7))
    pushed = PARTS.model_copy(update={"twist_error": (0.01, 0.05, 0.0)})
    rest = xi_bound(pushed, s, np.zeros(6), z, LAM, DT)
    assert rest == pytest.approx(pushed.xi0 + actuation_term(s, z, LAM, DT, 0.01))
    assert rest > 100 * pushed.xi0
