"""The approach certificate by the error envelope, the calibration envelope's guard, the
realisable input box, the depths held over an interval and the PnP depth estimate."""

from pathlib import Path

import numpy as np
import pytest

from replay.config.scenario import Scenario, load_scenario
from replay.config.ximodel import (
    Envelope,
    XiModel,
    load_xi_model,
    save_xi_model,
    xi_model_from_dict,
)
from replay.errors import ConfigError
from replay.stack.calibrate import (
    calibration_envelope,
    fit_input_box,
    held_residual_norms,
    one_step_residuals,
    realised_fraction,
)
from replay.stack.certify import certify, envelope_margins, outside_envelope
from replay.stack.model import nominal_step, predict
from replay.stack.residual import view_figures
from replay.stack.scene import build_scene, estimate_depths
from replay.stack.trigger import theory, trigger_terms
from replay.types import Plan

PAPER = Path(__file__).resolve().parents[3] / "datasets" / "scenarios" / "paper.toml"


def _plan(states: np.ndarray, inputs: np.ndarray) -> Plan:
    return Plan(inputs=inputs, states=states, cost=0.0, cost_nominal=0.0, success=True,
                status="ok", iterations=1, solve_ms=0.0, cpu_ms=0.0, terminal_active=False,
                terminal_met=True, terminal_value=0.0)


def _envelope_scenario() -> Scenario:
    sc = load_scenario(PAPER)
    return sc.replace(trigger={"approach": "envelope", "sigma": 0.5, "eps_hold": 1.0})


def test_envelope_margins_by_hand() -> None:
    sc = _envelope_scenario()
    s_star = np.asarray(sc.target.desired_features)
    unit = np.zeros(8)
    unit[0] = 1.0
    errs = [10.0, 8.0, 6.0, 7.0]  # ||e_hat_j||, j = 0..3
    states = np.array([s_star + e * unit for e in errs])
    beta = (0.5, 1.0, 1.5, 2.0)
    mg = envelope_margins(states, sc, beta, 0.5)
    # b = 10 + 0.5; d = 1: (i) b - 8 - 1 = 1.5; (ii) b - 0.5 (10 - 8) - 8 - 1 = 0.5
    # d = 2: (i) min(1.5, b - 6 - 1.5 = 3); (ii) b - 0.5 * 4 - 6 - 1.5 = 1.0
    # d = 3: (i) b - 7 - 2 = 1.5; (ii) b - 0.5 * 3 - 7 - 2 = 0.0
    assert mg == pytest.approx((0.5, 1.0, 0.0))


def test_envelope_margin_floor_is_eps_hold() -> None:
    sc = _envelope_scenario()
    s_star = np.asarray(sc.target.desired_features)
    unit = np.zeros(8)
    unit[1] = 1.0
    states = np.array([s_star + e * unit for e in (0.3, 0.3)])  # no progress near the goal
    mg = envelope_margins(states, sc, (0.1, 0.2), 0.1)
    assert mg[0] == pytest.approx(1.0 - 0.3 - 0.2)  # max(b - 0, eps_hold) = eps_hold


def test_guard_outside_the_calibration_envelope_grants_no_skip() -> None:
    sc = _envelope_scenario()
    z = np.asarray(build_scene(sc).z_star)
    s0 = np.asarray(sc.target.initial_features)
    plan = _plan(predict(s0, np.zeros((6, 6)), z, 600.0, 0.1), np.zeros((6, 6)))
    border, size = view_figures(s0, sc.mpc.u_bounds, sc.mpc.v_bounds)
    err = float(np.linalg.norm(s0 - np.asarray(sc.target.desired_features)))
    inside = Envelope(err + 1.0, 1.0, border - 1.0, (size - 1.0, size + 1.0),
                      (float(z.min()) - 0.1, float(z.max()) + 0.1))
    model = XiModel(eps_trk=0.1, xi0=0.0, k1=0.0, k2=0.0, width=640, envelope=inside.values)
    assert outside_envelope(plan, sc, z, model) == ""
    small = Envelope(err - 1.0, 1.0, border - 1.0, (size - 1.0, size + 1.0),
                     (float(z.min()) - 0.1, float(z.max()) + 0.1))
    far = model.model_copy(update={"envelope": small.values})
    why = outside_envelope(plan, sc, z, far)
    assert why.startswith("error ")
    terms = trigger_terms(plan, sc, z)
    th = theory(sc, z)
    v = certify(plan, sc, z, terms, far, (th.c_big_f, th.c_e, th.max_p))
    assert (v.d, v.certified, v.certificate.bound) == (1, False, "outside")


def test_calibration_envelope_and_scaling() -> None:
    sc = load_scenario(PAPER)
    s_star = np.asarray(sc.target.desired_features)
    tracked = np.array([s_star, s_star + 3.0, np.full(8, np.nan)])
    cmds = np.array([[0.1, 0, 0, 0, 0, 0], [0, 0.2, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0.0]])
    z = np.array([[0.6] * 4, [0.7] * 4, [np.nan] * 4])
    env = calibration_envelope(tracked, cmds, z, s_star, (sc.mpc.u_bounds, sc.mpc.v_bounds))
    assert env.error_px == pytest.approx(3.0 * np.sqrt(8))
    assert env.v_norm == pytest.approx(0.2) and env.depth_m == (0.6, 0.7)
    assert env.border_px == pytest.approx(239.0 - 95.0 - 3.0)
    half = env.scaled(0.5)
    assert half.error_px == pytest.approx(env.error_px / 2) and half.depth_m == env.depth_m
    assert Envelope.from_values(env.values) == env


def test_xi_model_file_with_envelope_and_box(tmp_path: Path) -> None:
    env = Envelope(10.0, 0.3, 5.0, (10.0, 40.0), (0.5, 2.0))
    m = XiModel(eps_trk=0.4, xi0=0.01, k1=1.0, k2=2.0, width=640, envelope=env.values,
                v_real=(0.1,) * 6)
    p = save_xi_model(m, tmp_path / "m.toml")
    back = load_xi_model(p)
    assert back == m and back.calibration == env
    assert back.scaled(320).calibration == env.scaled(0.5)
    plain = XiModel(eps_trk=0.4, xi0=0.01, k1=1.0, k2=2.0, width=640)
    assert "envelope" not in plain.to_dict() and "v_real" not in plain.to_dict()
    with pytest.raises(ConfigError, match="'envelope' must hold 7"):
        xi_model_from_dict({"eps_trk": 0.4, "xi0": 0.0, "k1": 0.0, "k2": 0.0, "width": 640,
                            "envelope": [1.0, 2.0]}, "m.toml")


def test_input_box_from_commanded_vs_achieved() -> None:
    vm = np.full(6, 0.5)
    cmds = np.array([[0.5, 0.5, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0], [0.0] * 6])
    ach = np.array([[0.2, 0.2, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0], [0.0] * 6])
    alpha = realised_fraction(cmds, ach)
    assert alpha[0] == pytest.approx(0.4) and alpha[1] == pytest.approx(1.0)
    assert np.isnan(alpha[2])
    # the unrealised step reached 0.2 of 0.5 along its direction: c = 0.4, times 0.9
    assert fit_input_box(cmds, ach, vm, margin=0.1) == pytest.approx((0.18,) * 6)
    assert fit_input_box(cmds[1:], ach[1:], vm) == pytest.approx((0.5,) * 6)
    small = np.array([[0.1, 0, 0, 0, 0, 0]])  # 0.2 of the box: below min_command, not a limit
    assert fit_input_box(small, 0.5 * small, vm) == pytest.approx((0.5,) * 6)


def test_scenario_input_set() -> None:
    sc = load_scenario(PAPER)
    assert sc.mpc.input_bounds == sc.mpc.v_max or sc.mpc.input_set == "realisable"
    box = sc.replace(mpc={"input_set": "box", "v_real": []})
    real = sc.replace(mpc={"input_set": "realisable", "v_real": [0.1] * 6})
    assert box.mpc.input_bounds == box.mpc.v_max and real.mpc.input_bounds == (0.1,) * 6
    assert box.controller_hash() != real.controller_hash()
    with pytest.raises(ConfigError, match=r"needs 'mpc\.v_real'.*or 'mpc\.joint_rate_limits'"):
        sc.replace(mpc={"input_set": "realisable", "v_real": [], "joint_rate_limits": []})
    both = real.replace(mpc={"joint_rate_limits": [1.0] * 8})  # the fitted box and the rows
    assert both.mpc.input_bounds == (0.1,) * 6 and both.mpc.joint_rate_rows
    assert not box.replace(mpc={"joint_rate_limits": [1.0] * 8}).mpc.joint_rate_rows


def test_held_depth_residuals_cover_the_drift() -> None:
    sc = load_scenario(PAPER)
    z0 = np.asarray(build_scene(sc).z_star)
    v = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])  # approach along the axis: depth shrinks
    zs = np.array([z0 - 0.02 * k for k in range(6)])
    feats = [np.asarray(sc.target.desired_features)]
    for k in range(5):
        feats.append(nominal_step(feats[-1], v, zs[k], 600.0, 0.1))
    s = np.array(feats)
    cmds = np.tile(v, (6, 1))
    own = np.linalg.norm(one_step_residuals(s, cmds, zs, 600.0, 0.1), axis=1)
    held = held_residual_norms(s, cmds, zs, 600.0, 0.1, lags=3)
    assert np.all(own < 1e-9)  # each step's own depths: the model exactly
    assert np.all(held[2:] > 1e-3) and np.all(held >= own)
    z_gap = zs.copy()
    z_gap[2] = np.nan  # a gap between logs: no lag across it
    held_gap = held_residual_norms(s, cmds, z_gap, 600.0, 0.1, lags=3)
    assert np.isnan(held_gap[2]) and held_gap[3] == pytest.approx(own[3], abs=1e-9)


def test_pnp_depths_match_the_scene() -> None:
    sc = load_scenario(PAPER)
    scene = build_scene(sc)
    z = estimate_depths(scene, np.asarray(sc.target.desired_features), 600.0)
    assert z is not None
    np.testing.assert_allclose(z, scene.z_star, rtol=1e-6)
    assert estimate_depths(scene, np.full(8, np.nan), 600.0) is None


def test_moving_depth_residuals_follow_the_motion() -> None:
    """Depths moved along the features and twists (as the realised rollout moves them) leave
    no residual on a trajectory of the model itself, where held ones leave the drift."""
    from replay.stack.model import predict_with_depths

    sc = load_scenario(PAPER)
    z0 = np.asarray(build_scene(sc).z_star)
    v = np.array([0.02, -0.01, 0.2, 0.01, 0.0, 0.02])
    s, zs = predict_with_depths(np.asarray(sc.target.desired_features), z0, np.tile(v, (6, 1)),
                                600.0, 0.1)
    cmds = np.tile(v, (7, 1))
    held = held_residual_norms(s, cmds, zs, 600.0, 0.1, lags=4)
    moving = held_residual_norms(s, cmds, zs, 600.0, 0.1, lags=4, moving=True)
    assert np.all(held[3:] > 1e-3)
    assert np.all(moving < 1e-9)


def test_the_approach_tube_follows_the_realised_twists() -> None:
    """With ``trigger.actuation = "plant"`` the approach certificate is about what the arm
    realises: a plan that makes progress is not certified when the arm realises nothing of
    it (no progress; with the rest hold, the robot rests and holds), and no approach is
    certified without realised twists."""
    from replay.stack.certify import NO_ACTUATION, realised_rollout, tube_centre

    sc = _envelope_scenario().replace(trigger={"actuation": "plant"})
    z = np.asarray(build_scene(sc).z_star)
    s0 = np.asarray(sc.target.initial_features)
    s_star = np.asarray(sc.target.desired_features)
    n = sc.mpc.horizon
    # a plan heading straight to s*: 20 % of the error a step
    states = np.array([s_star + (s0 - s_star) * 0.8**j for j in range(n + 1)])
    plan = _plan(states, np.tile([0.05, 0.0, 0.05, 0.0, 0.0, 0.0], (n, 1)))
    model = XiModel(eps_trk=0.1, xi0=0.01, k1=0.0, k2=0.0, width=640)
    terms = trigger_terms(plan, sc, z)
    th = theory(sc, z)
    consts = (th.c_big_f, th.c_e, th.max_p)
    plain = certify(plan, sc.replace(trigger={"actuation": "commanded"}), z, terms, model, consts)
    assert plain.certified and plain.d > 1  # the plan's own states make the progress
    still = np.zeros((n, 6))
    assert np.array_equal(tube_centre(plan, still, z, sc), np.tile(s0, (n + 1, 1)))
    no_rest = sc.replace(trigger={"rest": "none"})
    got = certify(plan, no_rest, z, terms, model, consts, realised=still)
    assert (got.d, got.certified) == (1, False)
    # the arm realises nothing, so the robot rests: with the rest hold it holds there
    rests = certify(plan, sc.replace(trigger={"rest": "hold"}), z, terms, model, consts,
                    realised=still)
    assert rests.certified and rests.hold and rests.certificate.phase == "rest"
    none = certify(plan, sc, z, terms, model, consts, realised=None)
    assert (none.d, none.certified, none.certificate.bound) == (1, False, NO_ACTUATION)
    centre, depths = realised_rollout(plan, plan.inputs, z, sc)
    assert centre.shape == states.shape and depths.shape == (n + 1, z.size)
    assert tube_centre(plan, None, z, sc) is None


def test_a_hold_follows_the_plants_motion_at_rest() -> None:
    """A hold along the plant's motion at V = 0: the same d as the fixed hold when the
    plant stands still, a shorter one (or none) when its rest motion carries the
    features away, and the tube's centre is that motion's rollout."""
    from replay.stack.certify import certify_hold, certify_hold_moving, realised_rollout, tube

    sc = _envelope_scenario().replace(trigger={"actuation": "plant", "d_max": 20})
    z = np.asarray(build_scene(sc).z_star)
    s_star = np.asarray(sc.target.desired_features)
    s0 = s_star + 0.05
    plan = _plan(np.tile(s0, (7, 1)), np.zeros((6, 6)))
    model = XiModel(eps_trk=0.3, xi0=0.01, k1=0.5, k2=0.0, width=640)
    fixed = certify_hold(plan, sc, model)
    still = certify_hold(plan, sc, model, z, np.zeros((20, 6)))
    assert fixed is not None and still is not None
    assert still.d == fixed.d == 20 and still.certificate.phase == "hold"
    assert np.allclose(still.certificate.beta, fixed.certificate.beta, rtol=0, atol=1e-12)
    drift = np.tile([0.0, 0.0, 0.0, 0.0, 0.0, 0.02], (20, 1))  # a slow roll at rest
    moving = certify_hold_moving(plan, sc, model, z, drift)
    centre, zs = realised_rollout(plan, drift, z, sc)
    assert moving is not None and 1 <= moving.d < still.d
    j = moving.d
    beta0 = model.tracker_bound(float(np.linalg.norm(s0 - s_star)))
    beta = tube(centre, drift, zs, 600.0, 0.1, model, beta0).beta
    assert np.allclose(moving.certificate.beta, beta[: j + 1], rtol=0, atol=1e-12)
    assert float(np.linalg.norm(centre[j] - s_star)) + beta[j] <= sc.trigger.eps_hold
    assert float(np.linalg.norm(centre[j + 1] - s_star)) + beta[j + 1] > sc.trigger.eps_hold
