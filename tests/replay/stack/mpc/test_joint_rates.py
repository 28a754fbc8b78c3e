"""The realisable set through the Jacobian (``mpc.input_set = "realisable"`` with
``mpc.joint_rate_limits``): the platform's joint-rate
limits through the plant's joint-rate map ``R`` at the trigger are rows of the OCP,
``|R V_j| <= (1 - rate_margin) joint_rate_limits``. Every back-end keeps them and agrees
on the plan; without a map no row binds (the box alone); a bad map is refused."""

from __future__ import annotations

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.errors import ConfigError
from replay.stack.mpc import FastMpc, IpoptMpc, Mpc
from replay.stack.mpc.closed_loop_states import ClosedLoop
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.kernel import cache_key
from replay.stack.mpc.opti_reference import OptiMpc

LIMITS = (0.8, 0.8, 1.0, 1.6, 1.6, 1.6, 1.6, 1.6)  # [m/s, rad/s] per joint
STEPS = (3, 20, 60)


@pytest.fixture(scope="module")
def jac_sc(sc: Scenario) -> Scenario:
    return sc.replace(mpc={"input_set": "realisable", "v_real": [],
                           "joint_rate_limits": list(LIMITS)})


def _rate_map(scale: float, seed: int = 5) -> np.ndarray:
    """8 joints' rates per unit twist: ``scale`` times a random well-spread map."""
    return scale * np.random.default_rng(seed).standard_normal((8, 6))


def _bound(sc: Scenario) -> np.ndarray:
    return (1.0 - sc.mpc.rate_margin) * np.asarray(sc.mpc.joint_rate_limits)


def test_without_a_map_the_box_alone(sc: Scenario, jac_sc: Scenario, cl: ClosedLoop) -> None:
    box = FastMpc(sc.replace(mpc={"input_set": "box"}), cl.z_star)
    rows = FastMpc(jac_sc, cl.z_star)
    for k in STEPS:
        a = box.solve(cl.states[k], warm=cl.warm(k))
        b = rows.solve(cl.states[k], warm=cl.warm(k))
        assert a.success and b.success
        np.testing.assert_allclose(b.inputs, a.inputs, atol=1e-7)


def _backends(sc: Scenario, z: np.ndarray) -> list[Mpc]:
    compiled, casadi = FastMpc(sc, z), FastMpc(sc, z)
    casadi.kernel = None  # the sqpmethod path, as without a compiler
    return [compiled, casadi, IpoptMpc(sc, z), OptiMpc(sc, z)]


def test_the_rows_bind_and_every_backend_keeps_them(jac_sc: Scenario, cl: ClosedLoop) -> None:
    r = _rate_map(8.0)  # 8x a unit map: the box's 0.5 twists would ask for rates ~10x over
    bound = _bound(jac_sc)
    for k in STEPS[:2]:
        plans = [mpc.solve(cl.states[k], warm=cl.warm(k), rates=r)
                 for mpc in _backends(jac_sc, cl.z_star)]
        for p in plans:
            assert p.success, (k, p.backend, p.status)
            used = np.abs(p.inputs @ r.T)  # (N, 8) joint rates
            assert np.all(used <= bound + 1e-6), (k, p.backend)
        assert np.max(np.abs(plans[0].inputs @ r.T) / bound) > 0.999  # a row binds
        for p in plans[1:]:
            assert abs(p.cost - plans[0].cost) <= 1e-5 * plans[0].cost, (k, p.backend)
            np.testing.assert_allclose(p.inputs[0], plans[0].inputs[0], atol=1e-4)


def test_the_rows_are_another_library_and_bad_maps_are_refused(
        sc: Scenario, jac_sc: Scenario, cl: ClosedLoop) -> None:
    a, b = FastMpc(sc, cl.z_star), FastMpc(jac_sc, cl.z_star)
    assert b.kernel is not None, b.kernel_note
    assert cache_key(Condensed(a.ocp)) != cache_key(Condensed(b.ocp))
    assert b.ocp.nz == a.ocp.nz + 48 and b.ocp.rate_rows == 8
    for bad in (np.zeros((7, 6)), np.full((8, 6), np.inf)):
        with pytest.raises(ValueError, match="joint-rate map"):
            b.solve(cl.states[3], rates=bad)


def test_the_scenario_keys(sc: Scenario, jac_sc: Scenario) -> None:
    with pytest.raises(ConfigError, match="joint_rate_limits"):
        sc.replace(mpc={"input_set": "realisable", "v_real": []})
    assert jac_sc.controller_hash() != sc.controller_hash()
    assert sc.replace(mpc={"rate_margin": 0.3}).controller_hash() == sc.controller_hash()
    assert (jac_sc.replace(mpc={"rate_margin": 0.3}).controller_hash()
            != jac_sc.controller_hash())
