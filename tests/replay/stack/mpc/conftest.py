"""Fixtures of the MPC tests: the paper scenario and the states of its closed loop."""

from __future__ import annotations

import pytest

from replay.config.scenario import Scenario
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario


@pytest.fixture(scope="session")
def sc() -> Scenario:
    return paper_scenario()


@pytest.fixture(scope="session")
def cl(sc: Scenario) -> ClosedLoop:
    return closed_loop(sc)
