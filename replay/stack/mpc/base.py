"""The MPC interface: one OCP (9a)-(9d), several back-ends."""

from __future__ import annotations

from abc import ABC, abstractmethod

from replay.types import F64, Plan


class Mpc(ABC):
    """Solves the OCP from the measured features; stateless between calls.

    ``warm`` is the previous plan and ``shift`` the number of steps since it was made:
    the initial guess is that plan shifted by ``shift`` (the last input repeated). The
    call never raises for an infeasible or failed solve: it returns ``success = False``
    with the documented fallback (the shifted previous plan, else zero velocity).
    """

    backend: str = ""

    @abstractmethod
    def solve(
        self, s: F64, z: F64 | None = None, warm: Plan | None = None, shift: int = 1,
        actuation: F64 | None = None, rates: F64 | None = None,
    ) -> Plan:
        """``s`` measured features [px]; ``z`` measured depths [m] (known-depth case);
        ``actuation``: the plant's 6x6 map from the commanded to the realised twist at
        this instant (``mpc.actuation = "plant"``; None: the identity); ``rates``: its
        joint rates per unit twist, m x 6 (``mpc.joint_rate_limits``; None: no
        joint-rate row binds)."""
