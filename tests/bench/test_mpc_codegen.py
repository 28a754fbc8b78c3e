"""CasADi's generated SQP of the benchmark (``bench/mpc_codegen.py``) against the compiled
kernel, on states of the paper closed loop."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from replay.stack.mpc import FastMpc
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario
from replay.stack.mpc.condensed import Condensed
from replay.stack.mpc.fast import KERNEL_MAX_ITER, TOL
from replay.stack.mpc.kernel import KernelResult
from replay.types import F64

ROOT = Path(__file__).resolve().parents[2]
#: the saturated start (the kernel stops at its iteration limit on 0-3) and the approach
STATES = (0, 1, 2, 3, 4, 8, 20, 50, 99)


pytestmark = pytest.mark.needs_compiler  # the kernel and the generated C are compiled


@pytest.fixture(scope="module")
def codegen() -> ModuleType:
    if str(ROOT) not in sys.path:  # bench/ is not an installed package
        sys.path.insert(0, str(ROOT))
    return importlib.import_module("bench.mpc_codegen")


@pytest.fixture(scope="module")
def cl() -> ClosedLoop:
    return closed_loop(paper_scenario())


@pytest.fixture(scope="module")
def fast(cl: ClosedLoop) -> FastMpc:
    mpc = FastMpc(cl.scenario, cl.z_star)
    if mpc.kernel is None:  # a compiler is there (the module's marker): the build failed
        pytest.fail(f"no compiled kernel to compare with: {mpc.kernel_note}")
    return mpc


def _start(fast: FastMpc, cl: ClosedLoop, k: int) -> F64:
    warm = cl.warm(k)
    return fast.ocp.shifted_inputs(warm, 1) if warm is not None else fast.ocp.zero_inputs


def _run(fn: object, u0: F64, cl: ClosedLoop, k: int) -> tuple[F64, F64, F64]:
    v, x, fvc = fn(u0.reshape(-1), cl.states[k], cl.z_star)  # type: ignore[operator]
    return np.asarray(v).reshape(-1), np.asarray(x).reshape(-1), np.asarray(fvc).reshape(-1)


def _against_kernel(codegen: ModuleType, fast: FastMpc, cl: ClosedLoop,
                    formulation: str) -> Iterator[tuple[int, KernelResult, F64, F64, F64]]:
    """``(k, kernel result, v, X, [f, violation, converged])`` over ``STATES``: the kernel
    and the (uncompiled) solver function of ``formulation`` from the same inputs."""
    assert fast.kernel is not None
    fn = codegen.solver_function(Condensed(fast.ocp), formulation, KERNEL_MAX_ITER, TOL)
    for k in STATES:
        u0 = _start(fast, cl, k)
        ref = fast.kernel.solve(u0, cl.states[k], cl.z_star, KERNEL_MAX_ITER, TOL)
        yield (k, ref, *_run(fn, u0, cl, k))


def test_condensed_solver_takes_the_kernel_s_iterates(
    codegen: ModuleType, fast: FastMpc, cl: ClosedLoop
) -> None:
    """The kernel's NLP, Hessian, line search and stopping test: where the kernel
    converges, so does sqpmethod, to the same point (measured: 5e-15 in the inputs);
    where the kernel stops at its iteration limit, so does sqpmethod."""
    for k, ref, v, x, fvc in _against_kernel(codegen, fast, cl, "condensed"):
        assert (fvc[2] == 1.0) == (ref.code == 0), k
        if ref.code == 0:
            assert float(np.max(np.abs(v - ref.v))) <= 1e-10, k
            assert float(np.max(np.abs(x - ref.states.reshape(-1)))) <= 1e-8, k  # [px]
            assert abs(fvc[0] - ref.objective) <= 1e-12 * ref.objective, k


def test_shooting_solver_reaches_the_kernel_s_optimum(
    codegen: ModuleType, fast: FastMpc, cl: ClosedLoop
) -> None:
    """The multiple-shooting NLP (exact Hessian) converges on every state, also where the
    kernel needs the fallback, and meets the kernel's optimum where the kernel converges
    (measured: up to 2.5e-7 in the inputs, both at tol 1e-8)."""
    for k, ref, v, _, fvc in _against_kernel(codegen, fast, cl, "shooting"):
        assert fvc[2] == 1.0 and fvc[1] <= 1e-9, k
        if ref.code == 0:
            assert float(np.max(np.abs(v - ref.v))) <= 1e-6, k
            assert abs(fvc[0] - ref.objective) <= 1e-8 * ref.objective, k


def test_generated_c_solves_as_the_function_and_plans_as_fast(
    codegen: ModuleType, fast: FastMpc, cl: ClosedLoop
) -> None:
    """The compiled C of the shooting solver (about 7 s to build on a cold cache) gives
    the function's answer, and in the fast back-end's place the same plans (within the
    benchmark's agreement tolerance)."""
    mpc = codegen.CodegenMpc(cl.scenario, cl.z_star, "shooting")
    assert isinstance(mpc.kernel, codegen.GeneratedSqp), mpc.kernel_note
    fn = codegen.solver_function(Condensed(mpc.ocp), "shooting", KERNEL_MAX_ITER, TOL)
    for k in (0, 20, 99):
        u0 = _start(fast, cl, k)
        got = mpc.kernel.solve(u0, cl.states[k], cl.z_star, KERNEL_MAX_ITER, TOL)
        v, x, fvc = _run(fn, u0, cl, k)
        np.testing.assert_allclose(got.v, v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.states.reshape(-1), x, rtol=0, atol=1e-9)
        assert got.code == (0 if fvc[2] == 1.0 else 1)
        a, b = mpc.solve(cl.states[k], warm=cl.warm(k)), fast.solve(cl.states[k], warm=cl.warm(k))
        assert a.success and b.success, (k, a.status, b.status)
        assert float(np.max(np.abs(a.inputs - b.inputs))) <= 1e-6, k
        assert abs(a.cost - b.cost) <= 1e-6 * b.cost, k
    with pytest.raises(ValueError, match="iterations"):
        mpc.kernel.solve(_start(fast, cl, 5), cl.states[5], cl.z_star, 1, TOL, rti=True)
