"""``make demo``: the paper scenario under five trigger policies, recorded, replayed,
audited and compared.

1. Record the paper scenario (Section V: 911 steps, 640x480) with the PyBullet YouBot
   under ``periodic`` (the classic IBVS-MPC), the paper's ``self`` trigger (19),
   ``certified`` (tube certificates), ``event`` (the same certificates, and a monitor that
   tracks every frame inside an interval and calls when the features leave the tube) and
   the open-loop baseline ``fixed:K``, two recordings at a time
   (``out/paper-POLICY.mcap``; a log that is there already is kept).
2. Replay the certified log offline with the same policy: it must reproduce the recording
   (the exit code says so).
3. Audit every log and write the report with the policy comparison (``out/report``).
4. Print the comparison: calls and their reduction against periodic, skips (triggers with
   d > 1) and those without a certificate, the share of steps under a certificate, the
   audits that failed among those that bear on the policy, the final error from the
   truth, and whether the target stayed in view (7) at every step.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

from replay.config.scenario import Scenario, load_scenario
from replay.resources import builtin
from verify.analysis.compare import CompareRow
from verify.audits.coverage import fmt

#: the open-loop baseline's d: as many steps blind as the paper's self policy may grant
#: (N - 1 with N = 6), one call in five
FIXED_K = 5
POLICIES = ("periodic", "self", "certified", "event", f"fixed:{FIXED_K}")
#: the policy whose log is replayed to show the offline replay reproduces the recording
REPLAYED = "certified"


@dataclass(frozen=True)
class Recorded:
    """One recording of the demo."""

    policy: str
    path: Path
    line: str  # what to print about it


def paper() -> Scenario:
    """The paper scenario as shipped."""
    return load_scenario(builtin("scenarios", "paper"))


def record_policy(policy: str, path: Path, replace: bool = False) -> Recorded:
    """Record the paper scenario under ``policy`` into ``path`` (a worker's task;
    ``replace``: over the demo's own stale log there)."""
    from replay.plants.registry import make_plant
    from replay.runs.record import record_run

    sc = paper().replace(trigger={"policy": policy})
    rr = record_run(sc, path, make_plant("sim", sc), force=replace)
    r = rr.result
    return Recorded(policy, path, f"recorded {path}: {r.metric.line()}, final error "
                                  f"{fmt(r.final_error_px_truth, '.3f')} px (truth), "
                                  f"renderer {rr.renderer}, {rr.wall_s:.0f} s")


def stale(path: Path, sc: Scenario) -> str:
    """Why the log at ``path`` is not a recording of ``sc`` ("" when it is): missing,
    unreadable, or of another controller (its metadata's ``controller_hash``: the
    scenario, the policy and its xi model)."""
    from replay.errors import StibvsError
    from replay.log import open_log

    if not path.exists():
        return "missing"
    try:
        have = open_log(path).meta.get("controller_hash", "")
    except StibvsError as err:
        return f"unreadable ({err})"
    return "" if have == sc.controller_hash() else "recorded with another controller"


def record_all(con: Console, out: Path) -> dict[str, Path]:
    """Every policy's log: recorded now unless one of the same controller exists, two at a
    time (one on a one-CPU machine), in spawned processes (PyBullet's client is per
    process)."""
    paths = {pol: out / f"paper-{pol.replace(':', '')}.mcap" for pol in POLICIES}
    todo = []
    for pol, path in paths.items():
        why = stale(path, paper().replace(trigger={"policy": pol}))
        if not why:
            con.print(f"{path} exists: not recorded again (delete it to re-record)")
        else:
            if path.exists():
                con.print(f"{path}: {why}: the demo records it again in its place")
            todo.append(pol)
    if not todo:
        return paths
    workers = max(1, min(2, os.cpu_count() or 1, len(todo)))
    con.print(f"recording {', '.join(todo)} on the paper scenario ({paper().run.steps} "
              f"steps, {paper().camera.width}x{paper().camera.height}), {workers} at a time")
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futs = [pool.submit(record_policy, pol, paths[pol], paths[pol].exists())
                for pol in todo]
        for fut in as_completed(futs):
            con.print(escape(fut.result().line), soft_wrap=True)
    return paths


def comparison_table(rows: list[CompareRow]) -> Table:
    """The demo's headline: one row per policy (module docstring, item 4)."""
    sc = paper()
    t = Table(title=f"Paper scenario, PyBullet YouBot, {sc.camera.width}x{sc.camera.height}, "
                    f"{sc.run.steps} steps: one row per trigger policy")
    for col in ("policy", "calls", "reduction", "skips", "uncertified skips",
                "certified steps", "final error [px]", "target in view",
                "failed audits (of those that bear on the policy)"):
        t.add_column(escape(col), justify="left" if col.startswith("failed") else "right")
    for r in rows:
        view = {True: "yes", False: "NO", None: "n/a"}[r.in_image_every_step]
        src = "" if r.final_error_source == "truth" else f" ({r.final_error_source})"
        calls = str(r.vta_calls) + (f" (+{r.monitor_calls} monitor)" if r.monitor_calls else "")
        t.add_row(r.policy, calls, fmt(100 * r.reduction, ".1f", " %"),
                  str(r.skips), str(r.uncertified_skips),
                  fmt(100 * r.certified_steps_share, ".1f", " %"),
                  fmt(r.final_error_px, ".3f") + src, view,
                  escape(r.failed_audits or "none"))
    t.caption = ("calls: VTA calls = MPC solves (monitor: the event policy's tracking of the "
                 "frames inside an interval, no MPC); reduction against periodic; skips: triggers "
                 "with d > 1; certified steps: the share inside a certified interval; final "
                 "error: RMS over the 8 coordinates, from the truth; target in view: every "
                 "true feature inside (7) at every step")
    return t


def main() -> int:
    from replay.cli.main import print_summary
    from replay.runs.log import replay_log
    from verify.report.build import build_report

    t0 = time.perf_counter()
    con = Console(width=160)
    out = Path("out")
    out.mkdir(exist_ok=True)
    paths = record_all(con, out)
    res = replay_log(paths[REPLAYED], {"trigger": {"policy": REPLAYED}}, plant="log",
                     output=out / f"paper-{REPLAYED}.trace.mcap", force=True)
    print_summary(res)
    rep = build_report([paths[p] for p in POLICIES], out / "report")
    cmp = rep.compared.get(paper().name)
    if cmp is not None:
        order = {str(paths[p]): i for i, p in enumerate(POLICIES)}
        con.print(comparison_table(sorted(cmp.rows, key=lambda r: order.get(r.log, 99))))
        con.print(escape(f"the same table as Markdown and CSV: {cmp.out_dir}/compare.md, "
                         ".csv; every audit of every log: stibvs-verify audit LOG"),
                  soft_wrap=True)
    con.print(f"The report (open it in a browser): {rep.html}", soft_wrap=True)
    con.print(f"make demo: {time.perf_counter() - t0:.0f} s")
    return 0 if res.reproduced else 1


if __name__ == "__main__":
    sys.exit(main())
