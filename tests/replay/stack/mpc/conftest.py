"""Fixtures of the MPC tests: the paper scenario and the states of its closed loop."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import astuple, fields

import numpy as np
import pytest

from replay.config.scenario import Scenario
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario
from replay.types import Plan

TIMES = {"solve_ms", "cpu_ms"}  # the only fields of a Plan that may differ between solves


@pytest.fixture(scope="session")
def sc() -> Scenario:
    return paper_scenario()


@pytest.fixture(scope="session")
def cl(sc: Scenario) -> ClosedLoop:
    return closed_loop(sc)


def _assert_same_plan(a: Plan, b: Plan) -> None:
    for f, x, y in zip(fields(Plan), astuple(a), astuple(b), strict=True):
        if f.name in TIMES:
            continue
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, f.name


@pytest.fixture(scope="session")
def same_plan() -> Callable[[Plan, Plan], None]:
    """``same_plan(a, b)`` asserts two plans are the same bits (timings aside)."""
    return _assert_same_plan
