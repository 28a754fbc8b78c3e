from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.errors import ConfigError
from replay.stack.scene import build_scene
from replay.stack.weights import (
    chi2_quantile,
    derive_weights,
    lq_radius,
    rule_r_scale,
    solve_dare,
)

SCEN = Path(__file__).resolve().parents[3] / "datasets" / "scenarios"


@pytest.mark.parametrize(("name", "r_scale"), [
    ("paper", None), ("rotation", None), ("rotation-mild", None), ("border", None),
    ("disturbance", None), ("push", None), ("paper-noisy", None), ("paper-known-depth", None),
    ("paper-low-r", 0.01), ("paper-noisy-low-r", 0.01), ("paper-known-depth-low-r", 0.01),
])
def test_scenario_values_follow_the_stated_rules(name: str, r_scale: float | None) -> None:
    sc = load_scenario(SCEN / f"{name}.toml")
    w = derive_weights(sc.target.desired_features, build_scene(sc).z_star, sc.camera.focal_px,
                       sc.mpc.dt, sc.mpc.v_max, sc.noise.feature_sigma_px, sc.mpc.q, r_scale)
    assert sc.mpc.r_trans == pytest.approx(w.r_trans, rel=1e-9)
    assert sc.mpc.r_rot == pytest.approx(w.r_rot, rel=1e-9)
    assert sc.mpc.p == pytest.approx(w.p, rel=1e-6)
    assert sc.trigger.eps0 == pytest.approx(w.eps0, rel=1e-6)
    assert sc.trigger.alpha_ef == pytest.approx(w.alpha_ef, rel=1e-6)
    assert sc.trigger.xi_bar == pytest.approx(w.xi_bar, rel=1e-9)


def test_dare_scalar_oracle() -> None:
    # A = 1, B = b, Q = q, R = r: p = q/2 + sqrt(q^2/4 + q r / b^2)
    b, q, r = 0.5, 2.0, 3.0
    p = solve_dare(np.eye(1), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert p[0, 0] == pytest.approx(q / 2 + np.sqrt(q * q / 4 + q * r / b**2), rel=1e-9)


def test_dare_without_stabilising_solution_is_an_error() -> None:
    # A = 2 with no input: the unstable mode cannot be stabilised
    with pytest.raises(ConfigError, match="terminal weight: the DARE"):
        solve_dare(np.array([[2.0]]), np.array([[0.0]]), np.eye(1), np.eye(1))


def test_chi2_quantile_any_dimension() -> None:
    # 2 degrees of freedom: the quantile is -2 ln(1 - p) in closed form
    assert chi2_quantile(0.99, 2) == pytest.approx(-2.0 * np.log(0.01), rel=1e-12)
    assert chi2_quantile(0.99, 8) == pytest.approx(20.090235029663233, rel=1e-12)  # tables
    assert chi2_quantile(0.99, 12) > chi2_quantile(0.99, 8)


def test_scene_matches_desired_and_initial_features() -> None:
    sc = load_scenario(SCEN / "paper.toml")
    scene = build_scene(sc)
    assert scene.desired_residual_px < 1e-9
    assert scene.initial_residual_px < 0.3  # PnP on the paper's s(0)
    np.testing.assert_allclose(scene.features(scene.t_ct_desired, 600.0),
                               sc.target.desired_features, atol=1e-9)


def test_rule_r_scale_puts_the_slowest_lq_mode_at_the_ibvs_rate() -> None:
    sc = load_scenario(SCEN / "paper.toml")
    z = build_scene(sc).z_star
    s = sc.target.desired_features
    r = rule_r_scale(s, z, 600.0, 0.1)
    assert lq_radius(s, z, 600.0, 0.1, r) == pytest.approx(0.9, abs=1e-9)
    assert lq_radius(s, z, 600.0, 0.1, r * 1.01) > 0.9  # R as large as the rule allows
    assert lq_radius(s, z, 600.0, 0.1, 1.0) > lq_radius(s, z, 600.0, 0.1, 0.01)
