"""Calibration of the residual model's parts and of the tracker's bound by view
(replay.stack.calibrate_parts) on constructed runs whose depth error, actuation shortfall
and tracker noise are known."""

import numpy as np
import pytest

from replay.config.ximodel import XiModel
from replay.stack.calibrate import coverage, one_step_residuals
from replay.stack.calibrate_parts import (
    Truth,
    default_edges,
    fit_parts,
    fit_view_table,
    parts_coverage,
)
from replay.stack.model import realised_step
from replay.stack.residual import xi_bounds

LAM, DT = 554.0, 0.1
BASE = XiModel(eps_trk=0.4, xi0=0.0, k1=0.0, k2=0.0, width=640, quantile=1.0, margin=0.1)


def _run(seed: int, depth_err: float, short: float, steps: int = 300) -> Truth:
    """A run of the continuous model under random twists: the robot realises
    ``(1 - short)`` of each twist, the model's depths are the true ones times
    ``1 + U(-depth_err, depth_err)``."""
    rng = np.random.default_rng(seed)
    s = np.array([-60.0, -60, 60, -60, 60, 60, -60, 60]) + rng.normal(0, 20, 8)
    z = np.full(4, 0.9)
    feats, zt, cmds = [s], [z], []
    for _ in range(steps - 1):
        v = rng.uniform(-0.1, 0.1, 6) * 10 ** rng.uniform(-2, 0)
        cmds.append(v)
        s, z = realised_step(s, z, (1.0 - short) * v, LAM, DT)
        feats.append(s)
        zt.append(z)
    cmds.append(np.zeros(6))
    c, z_true = np.array(cmds), np.array(zt)
    z_model = z_true * (1.0 + rng.uniform(-depth_err, depth_err, z_true.shape))
    return Truth(np.array(feats), c, (1.0 - short) * c, z_model, z_true)


def test_each_part_is_fitted_to_its_own_error() -> None:
    m = fit_parts(_run(1, 0.005, 0.03), BASE, LAM, DT, moving=True)
    assert m.residual == "parts"
    assert m.depth_rel == pytest.approx(0.005 * 1.1, rel=0.02)  # max |z / z_true - 1|
    w0, w1, w2 = m.twist_error  # ||V_achieved - V|| = 0.03 ||V||: w1 (the bins' lower ends)
    assert w0 <= 1e-6 and 0.03 * 1.1 <= w1 + w2 * 0.05 <= 0.03 * 1.1 * 3.4  # bins <= 10/3 wide
    # what the two parts leave is the depth error's curvature and the step's own error
    assert m.xi_bar(0.1) < 0.01 * m.depth_rel * LAM


def test_held_out_coverage_of_the_whole_and_of_each_part() -> None:
    m = fit_parts(_run(1, 0.005, 0.03), BASE, LAM, DT, moving=True)
    for seed, depth_err in ((2, 0.005), (3, 0.02)):
        tr = _run(seed, depth_err, 0.03)
        res = one_step_residuals(tr.features, tr.commands, tr.z, LAM, DT, fine=True)
        n = res.shape[0]
        cov = coverage(xi_bounds(m, tr.features[:-1], tr.commands[:n], tr.z[:n], LAM, DT), res)
        parts = parts_coverage(m, tr, LAM, DT, fine=True)
        assert parts.actuation_inside == 1.0 and parts.remainder_inside == 1.0
        if depth_err == 0.005:
            assert cov.inside == 1.0 and parts.depth_inside == 1.0
        else:  # depths four times worse than trained on: the depth part says so, while
            # the whole, a worst case over the error's direction, may still cover
            assert parts.depth_inside < 0.3


def test_an_actuation_error_the_parts_do_not_know_is_left_to_the_remainder() -> None:
    tr = _run(4, 0.005, 0.03)
    blind = Truth(tr.features, tr.commands, None, tr.z, tr.z_true)  # no achieved twists
    m = fit_parts(blind, BASE, LAM, DT, moving=True)
    known = fit_parts(tr, BASE, LAM, DT, moving=True)
    assert m.twist_error == () and m.xi_bar(0.1) > known.xi_bar(0.1)
    res = one_step_residuals(tr.features, tr.commands, tr.z, LAM, DT, fine=True)
    n = res.shape[0]
    assert coverage(xi_bounds(m, tr.features[:-1], tr.commands[:n], tr.z[:n], LAM, DT),
                    res).inside == 1.0


def test_the_view_table_follows_where_the_tracker_is_worse() -> None:
    rng = np.random.default_rng(5)
    bounds = ((-300.0, 300.0), (-220.0, 220.0))
    shape = np.array([-50.0, -50, 50, -50, 50, 50, -50, 50])
    # the target in the middle (border 170 px) and near the right bound (border 20 px)
    mid = np.tile(shape, (400, 1))
    edge = mid + np.array([230.0, 0] * 4)
    truth = np.vstack([mid, edge])
    noise = np.vstack([rng.normal(0, 0.05, (400, 8)), rng.normal(0, 0.2, (400, 8))])
    m = fit_view_table(truth + noise, truth, bounds, BASE)
    be, se = default_edges(640)
    assert m.view_border == be and m.view_size == se
    cols = len(se)
    mid_bin, edge_bin = 3 * cols + 2, 0 * cols + 2  # size 70.7 px: the last size bin
    n = np.linalg.norm(noise, axis=1)
    assert m.eps_view[mid_bin] == pytest.approx(n[:400].max() * 1.1)
    assert m.eps_view[edge_bin] == pytest.approx(n[400:].max() * 1.1)
    assert sum(x >= 0 for x in m.eps_view) == 2  # the other bins had no frames
    assert m.view_bound(20.0, 70.7) > 2 * m.view_bound(170.0, 70.7)


def test_a_twist_the_robot_makes_unasked_goes_to_w0() -> None:
    tr = _run(6, 0.005, 0.0)
    rng = np.random.default_rng(6)
    push = rng.normal(size=tr.commands.shape)
    push *= 0.01 / np.linalg.norm(push, axis=1, keepdims=True)  # 0.01 m/s, any command
    m = fit_parts(Truth(tr.features, tr.commands, tr.commands + push, tr.z, tr.z_true),
                  BASE, LAM, DT, moving=True)
    assert m.twist_error[0] == pytest.approx(0.01 * 1.1, rel=1e-6)
    assert m.twist_error_bound(0.0) == pytest.approx(0.011, rel=1e-6)  # also at rest
