"""Closed loops of the stack on the kinematic plant: the comparison table of the periodic
and self-triggered policies, and the sweep over the assumed xi_bar and the norm choice
(``python -m verify.workflows.sweep`` prints both for the paper scenario)."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from replay.config.scenario import Scenario, load_scenario
from replay.engine.build import build_engine
from replay.engine.engine import HistorySink
from replay.engine.summary import RunResult
from replay.plants.kinematic import KinematicPlant
from replay.resources import builtin
from replay.stack.scene import build_scene
from replay.types import StepRecord

SWEEP_XI = (5.0, 1.0, 0.5, 0.1, 0.01, 0.001)
SWEEP_NORMS = ("literal", "squared")


def run_kinematic(
    sc: Scenario, policy: str | None = None, keep: bool = False
) -> tuple[RunResult, list[StepRecord]]:
    """One closed loop of ``sc`` (tracker "ideal") on the kinematic plant."""
    over = {"policy": policy} if policy else {}
    sc = sc.replace(trigger=over, run={"tracker": "ideal"})
    scene = build_scene(sc)
    engine = build_engine(sc, scene)
    hist = HistorySink()
    res = engine.run(KinematicPlant(sc, scene), sc.run.steps, sinks=[hist] if keep else [])
    return res, hist.records


@dataclass(frozen=True)
class SweepRow:
    xi_bar: float
    norm: str
    result: RunResult


def sweep(
    sc: Scenario, xis: Iterable[float] = SWEEP_XI, norms: Iterable[str] = SWEEP_NORMS
) -> list[SweepRow]:
    """The self policy for each assumed xi_bar [px] and norm choice (all else fixed)."""
    rows = []
    for norm in norms:
        for xi in xis:
            s2 = sc.replace(trigger={"xi_bar": xi, "norm": norm})
            rows.append(SweepRow(xi, norm, run_kinematic(s2, "self")[0]))
    return rows


def hist_text(h: dict[int, int]) -> str:
    """``d:count`` pairs in order of d."""
    return " ".join(f"{d}:{n}" for d, n in sorted(h.items()))


def comparison_table(sc: Scenario,
                     policies: tuple[str, ...] = ("periodic", "self", "self-first")) -> Table:
    """The policies' closed loops on the kinematic plant."""
    t = Table(title=f"Kinematic closed loop, {sc.name} scenario, {sc.run.steps} steps")
    for col in ("policy", "VTA calls", "MPC solves", "reduction", "uncertified",
                "final error [px]", "max 1-step residual [px]", "in image", "d histogram"):
        t.add_column(escape(col), justify="right")
    for pol in policies:
        r, _ = run_kinematic(sc, pol)
        t.add_row(pol, str(r.vta_calls), str(r.mpc_solves), f"{100 * r.reduction:.1f} %",
                  str(r.uncertified), f"{r.final_error_px_truth:.3f}",
                  f"{r.max_one_step_residual_px:.2f}", "yes" if r.features_in_image else "NO",
                  hist_text(r.d_hist))
    return t


def sweep_table(sc: Scenario) -> Table:
    """The self policy against the assumed xi_bar and the norm (:func:`sweep`)."""
    t = Table(title="Self policy against the assumed xi_bar and the norm of L_Q, L_P")
    for col in ("norm", "xi_bar [px]", "triggers", "reduction", "uncertified share",
                "final error [px]", "d histogram (self)", "d histogram (first-failure)"):
        t.add_column(escape(col), justify="right")
    for row in sweep(sc):
        r = row.result
        share = r.uncertified / max(r.vta_calls, 1)
        t.add_row(row.norm, f"{row.xi_bar:g}", str(r.vta_calls), f"{100 * r.reduction:.1f} %",
                  f"{100 * share:.1f} %", f"{r.final_error_px_truth:.3f}", hist_text(r.d_hist),
                  hist_text(r.d_first_hist))
    return t


def main() -> int:
    sc = load_scenario(builtin("scenarios", "paper"))
    con = Console(width=160)
    con.print(comparison_table(sc))
    con.print(sweep_table(sc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
