"""The later stages of ``make demo``: record the paper scenario with the PyBullet YouBot
(the ``sim`` plant of the registry; periodic and self, 911 steps at 640x480, only if the
logs are not there yet), replay the self log with ``--policy self`` (it must reproduce the
recording), and write the report."""

from __future__ import annotations

from pathlib import Path

from rich.console import Console

from replay.cli.common import ProgressSink
from replay.cli.main import print_summary
from replay.config.scenario import load_scenario
from replay.plants.registry import make_plant
from replay.runs.log import replay_log
from replay.runs.record import record_run
from verify.report.build import build_report

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "out"


def record_if_missing(con: Console, policy: str) -> Path:
    """``out/paper-POLICY.mcap``, recorded now unless it exists."""
    path = OUT / f"paper-{policy}.mcap"
    if path.exists():
        con.print(f"{path} exists: not recorded again (delete it to re-record)")
        return path
    sc = load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml")
    sc = sc.replace(trigger={"policy": policy})
    bar = ProgressSink(sc.run.steps, f"recording paper ({policy})")
    try:
        rr = record_run(sc, path, make_plant("sim", sc), sinks=(bar,))
    finally:
        bar.close()
    r = rr.result
    con.print(f"recorded {path}: {r.vta_calls} VTA calls in {r.steps} steps, final error "
              f"{r.final_error_px_truth:.2f} px (truth), renderer {rr.renderer}, {rr.wall_s:.0f} s")
    return path


def demo_pipeline(con: Console) -> int:
    OUT.mkdir(exist_ok=True)
    logs = [record_if_missing(con, pol) for pol in ("periodic", "self")]
    res = replay_log(logs[1], {"trigger": {"policy": "self"}}, plant="log",
                     output=OUT / "paper-self.trace.mcap", force=True)
    print_summary(res)
    rep = build_report(logs, OUT / "report")
    shown = rep.html.relative_to(Path.cwd()) if rep.html.is_relative_to(Path.cwd()) else rep.html
    con.print(f"\nThe report (open it in a browser): {shown}", soft_wrap=True)
    return 0 if res.reproduced else 1
