from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import load_scenario
from replay.stack.scene import build_scene
from replay.stack.weights import dare_identity, derive_weights

SCEN = Path(__file__).resolve().parents[3] / "datasets" / "scenarios"


@pytest.mark.parametrize("name", ["paper", "rotation", "border", "disturbance"])
def test_scenario_values_follow_the_stated_rules(name: str) -> None:
    sc = load_scenario(SCEN / f"{name}.toml")
    w = derive_weights(sc.target.desired_features, build_scene(sc).z_star, sc.camera.focal_px,
                       sc.mpc.dt, sc.mpc.v_max, sc.noise.feature_sigma_px, sc.mpc.q)
    assert sc.mpc.r_trans == pytest.approx(w.r_trans, rel=1e-9)
    assert sc.mpc.r_rot == pytest.approx(w.r_rot, rel=1e-9)
    assert sc.mpc.p == pytest.approx(w.p, rel=1e-6)
    assert sc.trigger.eps0 == pytest.approx(w.eps0, rel=1e-6)
    assert sc.trigger.alpha_ef == pytest.approx(w.alpha_ef, rel=1e-6)
    assert sc.trigger.xi_bar == pytest.approx(w.xi_bar, rel=1e-9)


def test_dare_scalar_oracle() -> None:
    # A = 1, B = b, Q = q, R = r: p = q/2 + sqrt(q^2/4 + q r / b^2)
    b, q, r = 0.5, 2.0, 3.0
    p = dare_identity(np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert p[0, 0] == pytest.approx(q / 2 + np.sqrt(q * q / 4 + q * r / b**2), rel=1e-9)


def test_scene_matches_desired_and_initial_features() -> None:
    sc = load_scenario(SCEN / "paper.toml")
    scene = build_scene(sc)
    assert scene.desired_residual_px < 1e-9
    assert scene.initial_residual_px < 0.3  # PnP on the paper's s(0)
    np.testing.assert_allclose(scene.features(scene.t_ct_desired, 600.0),
                               sc.target.desired_features, atol=1e-9)
