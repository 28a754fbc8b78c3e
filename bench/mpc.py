"""MPC benchmark: the whole ``solve`` call [ms] over the states of the 100-step paper
closed loop (:func:`replay.stack.mpc.closed_loop_states.closed_loop`), warm-started from the
loop's previous plan (shift 1), each state solved ``REPEATS`` times per back-end.

Rows: ``mpc_fast_p50_ms``, ``mpc_fast_p95_ms`` (FastMpc), ``mpc_ipopt_p50_ms``
(IpoptMpc), ``mpc_opti_ipopt_p50_ms`` (Opti + IPOPT, warm), ``mpc_opti_ipopt_cold_p50_ms``
(the same Opti instance, initial guess ``U = 0, X = s``), ``mpc_speedup`` = Opti warm p50
over fast p50 [x]. The IPOPT rows run the loop once (they are slow, and steady).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from replay.stack.mpc import FastMpc, IpoptMpc, Mpc
from replay.stack.mpc.closed_loop_states import ClosedLoop, closed_loop, paper_scenario
from replay.stack.mpc.opti_reference import OptiMpc

REPEATS = 5


def _times(mpc: Mpc, cl: ClosedLoop, repeats: int, warm: bool = True) -> list[float]:
    out: list[float] = []
    for _ in range(repeats):
        for k, s in enumerate(cl.states):
            out.append(mpc.solve(s, warm=cl.warm(k) if warm else None).solve_ms)
    return out


def _row(name: str, value: float, unit: str = "ms") -> dict[str, Any]:
    return {"name": name, "value": float(value), "unit": unit}


def bench_mpc() -> list[dict[str, Any]]:
    """Measure the rows of the module docstring."""
    cl = closed_loop(paper_scenario())
    fast = _times(FastMpc(cl.scenario, cl.z_star), cl, REPEATS)
    ipopt = _times(IpoptMpc(cl.scenario, cl.z_star), cl, 1)
    opti_mpc = OptiMpc(cl.scenario, cl.z_star)
    opti = _times(opti_mpc, cl, 1)
    opti_cold = _times(opti_mpc, cl, 1, warm=False)
    f50 = float(np.median(fast))
    o50 = float(np.median(opti))
    return [
        _row("mpc_fast_p50_ms", f50),
        _row("mpc_fast_p95_ms", float(np.percentile(fast, 95))),
        _row("mpc_ipopt_p50_ms", float(np.median(ipopt))),
        _row("mpc_opti_ipopt_p50_ms", o50),
        _row("mpc_opti_ipopt_cold_p50_ms", float(np.median(opti_cold))),
        _row("mpc_speedup", o50 / f50, "x"),
    ]


if __name__ == "__main__":
    for r in bench_mpc():
        print(f"{r['name']:32s} {r['value']:10.3f} {r['unit']}")
