"""The OCP with the plant's actuation map (``mpc.actuation = "plant"``): its model (5)
moves the camera with ``M V``. With ``M = I`` it is the paper's OCP; an input column that
M maps to nothing is not used (it only costs R); every back-end, the compiled one
included, predicts with the same map; a bad map is refused."""

from __future__ import annotations

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.model import predict
from replay.stack.mpc import FastMpc, IpoptMpc, Mpc, RtiMpc
from replay.stack.mpc.closed_loop_states import ClosedLoop
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.kernel import cache_key
from replay.stack.mpc.opti_reference import OptiMpc

STEPS = (3, 20, 60)  # closed-loop states: saturated, mid-way, near the goal


@pytest.fixture(scope="module")
def plant_sc(sc: Scenario) -> Scenario:
    return sc.replace(mpc={"actuation": "plant"})


def _map(seed: int = 3) -> np.ndarray:
    """A well-conditioned map a little off the identity (an arm realising most of V)."""
    rng = np.random.default_rng(seed)
    return np.eye(6) * 0.8 + 0.05 * rng.standard_normal((6, 6))


def test_identity_map_is_the_papers_ocp(sc: Scenario, plant_sc: Scenario,
                                        cl: ClosedLoop) -> None:
    paper, mapped = FastMpc(sc, cl.z_star), FastMpc(plant_sc, cl.z_star)
    assert mapped.kernel is not None, mapped.kernel_note
    for k in STEPS:
        a = paper.solve(cl.states[k], warm=cl.warm(k))
        b = mapped.solve(cl.states[k], warm=cl.warm(k), actuation=np.eye(6))
        c = mapped.solve(cl.states[k], warm=cl.warm(k))  # no map: the identity
        assert a.success and b.success
        np.testing.assert_allclose(b.inputs, a.inputs, atol=1e-7)
        assert abs(b.cost - a.cost) <= 1e-7 * a.cost  # both to the SQP's tolerance
        np.testing.assert_array_equal(c.inputs, b.inputs)


def _backends(sc: Scenario, z: np.ndarray) -> list[Mpc]:
    compiled, casadi = FastMpc(sc, z), FastMpc(sc, z)
    casadi.kernel = None  # the sqpmethod path, as without a compiler
    return [compiled, casadi, IpoptMpc(sc, z), RtiMpc(sc, z), OptiMpc(sc, z)]


def test_every_backend_predicts_with_the_map(plant_sc: Scenario, cl: ClosedLoop) -> None:
    """The plan's states are (5) rolled over ``M V``; the converged back-ends agree."""
    m = _map()
    for k in STEPS:
        plans = [mpc.solve(cl.states[k], warm=cl.warm(k), actuation=m)
                 for mpc in _backends(plant_sc, cl.z_star)]
        for p in plans:
            assert p.success, p.status
            want = predict(p.states[0], p.inputs @ m.T, cl.z_star, 600.0, 0.1)
            np.testing.assert_allclose(p.states, want, atol=1e-6)
        ref = plans[0]
        for p in plans[1:]:
            if p.backend == "rti":  # one SQP iteration: the map's model, not its optimum
                continue
            assert abs(p.cost - ref.cost) <= 1e-5 * ref.cost, (k, p.backend)
            np.testing.assert_allclose(p.inputs[0], ref.inputs[0], atol=1e-4)
        # the paper's OCP, solved from the same state, plans another input
        assert np.abs(ref.inputs[0] - cl.plans[k].inputs[0]).max() > 1e-3


@pytest.mark.parametrize("axis", [1, 3])  # Ty (the arm's singular direction), wx
def test_an_unrealised_direction_is_not_commanded(plant_sc: Scenario, cl: ClosedLoop,
                                                  axis: int) -> None:
    m = np.eye(6)
    m[:, axis] = 0.0  # the arm realises nothing of this input
    mpc = FastMpc(plant_sc, cl.z_star)
    for k in STEPS:
        plan = mpc.solve(cl.states[k], warm=cl.warm(k), actuation=m)
        assert plan.success
        assert np.abs(plan.inputs[:, axis]).max() <= 1e-7
        assert np.abs(cl.plans[k].inputs[:, axis]).max() > 1e-3  # the paper's OCP uses it


def test_the_compiled_kernel_of_a_map_is_another_library(sc: Scenario, plant_sc: Scenario,
                                                         cl: ClosedLoop) -> None:
    a, b = FastMpc(sc, cl.z_star), FastMpc(plant_sc, cl.z_star)
    assert Condensed(a.ocp).shape != Condensed(b.ocp).shape
    assert cache_key(Condensed(a.ocp)) != cache_key(Condensed(b.ocp))
    assert b.ocp.nz == a.ocp.nz + 36


@pytest.mark.parametrize("bad", [np.eye(5), np.full((6, 6), np.nan)])
def test_a_bad_map_is_refused(plant_sc: Scenario, cl: ClosedLoop, bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="actuation map"):
        FastMpc(plant_sc, cl.z_star).solve(cl.states[3], actuation=bad)


def test_the_map_changes_the_controller_hash(sc: Scenario, plant_sc: Scenario) -> None:
    assert sc.replace(mpc={"actuation": "commanded"}).controller_hash() == sc.controller_hash()
    assert plant_sc.controller_hash() != sc.controller_hash()
