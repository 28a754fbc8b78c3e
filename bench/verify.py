"""Verify benchmarks, whole ``stibvs-verify`` processes (start-up included).

* ``audit_realtime_factor``: logged duration (steps * dt) of the periodic paper log (the
  one :mod:`bench.replay` records, 911 steps at 640x480) over the wall time of
  ``stibvs-verify audit LOG --json`` (which tracks every frame again for its audits), on
  one CPU, median of 3.
* ``report_speedup_2workers``: ``stibvs-verify report`` on 8 logs (the reference log of
  ``datasets/logs`` 8 times, as links in a temporary folder), wall time on one CPU over
  wall time on two, medians of 3 runs each, taken in turn (one CPU, two, one, ...: a drift
  of the machine's speed moves both alike; a new output folder each time: no cache).
  The report runs its per-log analyses in ``min(2, n)`` local worker processes and has
  no worker-count flag, so "1 worker" here is one CPU for both workers.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from bench import ROOT
from bench.replay import POLICIES, STEPS, ensure_log, process_wall_s

REFERENCE = ROOT / "datasets" / "logs" / "paper-self-352.mcap"
RUNS = 3
REPORT_LOGS = 8
DT = 0.1  # [s] the paper scenario's step


def _row(name: str, value: float, unit: str) -> dict[str, Any]:
    return {"name": name, "value": float(value), "unit": unit}


def bench_verify() -> list[dict[str, Any]]:
    """The rows of the module docstring."""
    import os

    exe = str(Path(sys.executable).parent / "stibvs-verify")
    cpus = sorted(os.sched_getaffinity(0))
    log, info = ensure_log(f"paper-{POLICIES[0]}.mcap", POLICIES[0], STEPS, 640)
    # exit 1 is a verdict (an audit failed), not a fault of the command
    audit = statistics.median(process_wall_s([exe, "audit", str(log), "--json"], cpus[-1:],
                                             ok=(0, 1)) for _ in range(RUNS))
    rows = [_row("audit_realtime_factor", int(info["steps"]) * DT / audit,
                 f"x (stibvs-verify audit on the paper log, 1 CPU, {audit:.1f} s)")]
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        logs = Path(tmp) / "logs"
        logs.mkdir()
        for i in range(REPORT_LOGS):
            (logs / f"ref-{i}.mcap").symlink_to(REFERENCE)
        if len(cpus) < 2:
            return rows
        runs: dict[int, list[float]] = {1: [], 2: []}
        for i in range(RUNS):  # in turn, so that a drift of the machine's speed moves both
            for n in (1, 2):
                runs[n].append(process_wall_s(
                    [exe, "report", str(logs), "-o", str(Path(tmp) / f"r{n}-{i}"), "--json"],
                    cpus[-n:], ok=(0, 1)))
        walls = {n: statistics.median(v) for n, v in runs.items()}
    rows += [_row("report_speedup_2workers", walls[1] / walls[2],
                  f"x (stibvs-verify report, {REPORT_LOGS} logs, 2 CPUs against 1, medians of "
                  f"{RUNS}: {walls[2]:.1f} s against {walls[1]:.1f} s)")]
    return rows


if __name__ == "__main__":
    for r in bench_verify():
        print(f"{r['name']:32s} {r['value']:10.3f} {r['unit']}")
