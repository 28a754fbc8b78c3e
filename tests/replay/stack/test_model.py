import casadi as ca
import numpy as np
import pytest

from replay.se3 import inv, se3_exp
from replay.stack.model import (
    interaction_matrix,
    interaction_matrix_sym,
    nominal_step,
    nominal_step_sym,
    predict,
    project,
)

LAM = 600.0


def _points() -> np.ndarray:
    return np.array([[-0.1, -0.05, 0.9], [0.12, -0.06, 1.1], [-0.08, 0.11, 0.8], [0.1, 0.09, 1.3]])


def _moved(pc: np.ndarray, t: float, v: np.ndarray) -> np.ndarray:
    """The points ``pc`` in the camera frame after the camera moved by the body twist
    ``v`` for ``t`` [s] (the points move inversely)."""
    tr = inv(se3_exp(t * v))
    out: np.ndarray = (tr[:3, :3] @ pc.T).T + tr[:3, 3]
    return out


def test_interaction_matrix_matches_finite_differences() -> None:
    pc = _points()
    s = project(pc, LAM)
    lmat = interaction_matrix(s, pc[:, 2], LAM)
    h = 1e-6
    for i in range(6):
        v = np.zeros(6)
        v[i] = 1.0
        # the camera moves by the body twist; points in the camera frame move inversely
        def seen(t: float, v: np.ndarray = v) -> np.ndarray:
            return project(_moved(pc, t, v), LAM)

        fd = (seen(h) - seen(-h)) / (2 * h)
        col = lmat[:, i]
        rel = np.linalg.norm(fd - col) / np.linalg.norm(col)
        assert rel <= 1e-6, (i, rel)


def test_interaction_matrix_hand_value() -> None:
    lm = interaction_matrix([100.0, -50.0], [2.0], 500.0)
    expect = np.array(
        [[-250.0, 0.0, 50.0, -10.0, -520.0, -50.0], [0.0, -250.0, -25.0, 505.0, 10.0, -100.0]]
    )
    np.testing.assert_allclose(lm, expect, rtol=0, atol=1e-12)


def test_numpy_and_casadi_share_one_formula() -> None:
    rng = np.random.default_rng(1)
    s = rng.uniform(-300, 300, 8)
    z = rng.uniform(0.5, 2.0, 4)
    v = rng.uniform(-0.5, 0.5, 6)
    sx = ca.SX.sym("s", 8)
    vx = ca.SX.sym("v", 6)
    f_l = ca.Function("L", [sx], [interaction_matrix_sym(sx, z, LAM)])
    np.testing.assert_allclose(np.array(f_l(s)), interaction_matrix(s, z, LAM), rtol=1e-14)
    f_f = ca.Function("f", [sx, vx], [nominal_step_sym(sx, vx, z, LAM, 0.1)])
    np.testing.assert_allclose(
        np.array(f_f(s, v)).ravel(), nominal_step(s, v, z, LAM, 0.1), rtol=1e-13
    )


def test_predict_rolls_the_nominal_model() -> None:
    s0 = np.array([-61.0, -38, 60, -38, -56, 95, 62, 92])
    z = np.full(4, 0.6)
    u = np.tile([0.01, 0, 0, 0, 0, 0.02], (3, 1))
    out = predict(s0, u, z, LAM, 0.1)
    assert out.shape == (4, 8)
    s = s0
    for j in range(3):
        s = nominal_step(s, u[j], z, LAM, 0.1)
        np.testing.assert_allclose(out[j + 1], s)


@pytest.mark.parametrize("depth", [0.3, 3.0])
def test_zero_twist_is_a_fixed_point(depth: float) -> None:
    s = np.arange(8.0)
    np.testing.assert_array_equal(nominal_step(s, np.zeros(6), depth, LAM, 0.1), s)


def test_depth_rate_matches_finite_differences() -> None:
    """dZ/dt of each point under each unit twist, against the moved points' depths."""
    from replay.stack.model import depth_rate

    pc = _points()
    s = project(pc, LAM)
    h = 1e-6
    for i in range(6):
        v = np.zeros(6)
        v[i] = 0.7

        def depth(t: float, v: np.ndarray = v) -> np.ndarray:
            return _moved(pc, t, v)[:, 2]

        fd = (depth(h) - depth(-h)) / (2 * h)
        assert np.allclose(depth_rate(s, pc[:, 2], v, LAM), fd, rtol=0.0, atol=1e-8), i
    rows = depth_rate(np.tile(s, (3, 1)), np.tile(pc[:, 2], (3, 1)), np.eye(6)[:3], LAM)
    assert rows.shape == (3, 4)  # one row per step
    assert np.allclose(rows[2], depth_rate(s, pc[:, 2], np.eye(6)[2], LAM))


def test_predict_with_depths_moves_them_and_holds_at_rest() -> None:
    from replay.stack.model import predict_with_depths

    pc = _points()
    s, z = project(pc, LAM), pc[:, 2]
    v = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])  # forward: every depth shrinks by 0.02 m
    states, depths = predict_with_depths(s, z, np.tile(v, (3, 1)), LAM, 0.1)
    assert states.shape == (4, 8) and depths.shape == (4, 4)
    assert np.allclose(depths, z - 0.02 * np.arange(4)[:, None], rtol=0.0, atol=1e-12)
    # the exact motion: u(t) = u0 Z0 / Z(t) (the depth schedule is exact here)
    exact = np.repeat(z, 2)[None, :] / np.repeat(depths, 2, axis=1) * s[None, :]
    assert np.max(np.abs(states - exact)) < 1e-5
    euler = predict(s, np.tile(v, (3, 1)), z, LAM, 0.1)
    assert np.max(np.abs(euler - exact)) > 100 * np.max(np.abs(states - exact))
    rest_s, rest_z = predict_with_depths(s, z, np.zeros((2, 6)), LAM, 0.1)
    assert np.array_equal(rest_s, np.tile(s, (3, 1))) and np.array_equal(rest_z, np.tile(z, (3, 1)))


def test_realised_step_follows_the_camera_motion() -> None:
    """Under a held body twist the camera moves by ``exp(dt V)``: the RK4 step with moving
    depths lands within a few thousandths of a pixel of the projected points, (5) does not."""
    from replay.stack.model import realised_step

    pc = _points()
    s, z = project(pc, LAM), pc[:, 2]
    v = np.array([0.1, -0.1, 0.25, 0.1, -0.15, 0.2])
    tr = inv(se3_exp(0.1 * v))
    moved = (tr[:3, :3] @ pc.T).T + tr[:3, 3]
    truth = project(moved, LAM)
    got, z1 = realised_step(s, z, v, LAM, 0.1)
    err = np.max(np.abs(got - truth))
    assert err < 0.02
    assert np.max(np.abs(nominal_step(s, v, z, LAM, 0.1) - truth)) > 10 * err
    assert np.max(np.abs(z1 - moved[:, 2])) < 1e-3
