"""The MPC of the OCP (9a)-(9d): one problem (:mod:`replay.stack.mpc.ocp`), three
back-ends (``fast``: the condensed SQP compiled to C, sqpmethod + qrqp behind it; ``rti``:
one iteration of that SQP per call; ``ipopt``: IPOPT), one interface (:class:`Mpc`)."""

from __future__ import annotations

from replay.config.scenario import Scenario
from replay.stack.mpc.base import Mpc
from replay.stack.mpc.fast import FastMpc
from replay.stack.mpc.ipopt import IpoptMpc
from replay.stack.mpc.rti import RtiMpc
from replay.types import F64

__all__ = ["FastMpc", "IpoptMpc", "Mpc", "RtiMpc", "make_mpc"]


def make_mpc(scenario: Scenario, z_star: F64) -> Mpc:
    """The back-end named by ``scenario.mpc.backend`` (``fast``, ``rti`` or ``ipopt``)."""
    if scenario.mpc.backend == "ipopt":
        return IpoptMpc(scenario, z_star)
    if scenario.mpc.backend == "fast":
        return FastMpc(scenario, z_star)
    if scenario.mpc.backend == "rti":
        return RtiMpc(scenario, z_star)
    raise ValueError(f"unknown MPC backend {scenario.mpc.backend!r}")
