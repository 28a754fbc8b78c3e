"""``make demo``: the paper scenario end to end.

1. the nominal closed loop of the stack on the kinematic plant, periodic against self,
   and the sweep of the assumed xi_bar for both norm choices (issue: the stack);
2. a recording with the PyBullet YouBot (if the log is not there yet), its replay with
   ``--policy self``, and the verification report (later stages, when present).
"""

from __future__ import annotations

import sys

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from replay.config.scenario import load_scenario
from replay.resources import builtin
from verify.workflows.sweep import hist_text, run_kinematic, sweep

PAPER = builtin("scenarios", "paper")


def comparison_table(policies: tuple[str, ...] = ("periodic", "self", "self-first")) -> Table:
    sc = load_scenario(PAPER)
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


def sweep_table() -> Table:
    sc = load_scenario(PAPER)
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
    con = Console(width=160)
    con.print(comparison_table())
    con.print(sweep_table())
    from verify.workflows.pipeline import demo_pipeline

    return demo_pipeline(con)


if __name__ == "__main__":
    sys.exit(main())
