"""``make bench``: run every benchmark, print one table, write ``bench-results.json``
(a JSON list of ``{"name", "value", "unit"}``) and ``bench-results.txt`` at the repo root.

Figures are medians measured in this run on this machine (2 shared cores: they move by
up to 30 % between runs); ratios are taken within the run. ``machine_calibration_ms`` (the
calibration workload of :mod:`replay.log.provenance`, before and after the run) says how
fast the machine was: figures of two runs compare only at a similar calibration.
"""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: module, function: each returns a list of {"name", "value", "unit"} rows
SUITES = (
    ("bench.mpc", "bench_mpc"),
    ("bench.trackers", "bench_trackers"),
    ("bench.decode", "bench_decode"),
    ("bench.record", "bench_record"),
    ("bench.replay", "bench_replay"),
    ("bench.verify", "bench_verify"),
)


def _run(mod: str, fn: str) -> list[dict[str, Any]]:
    from replay.cli.common import stdout_to_stderr

    with stdout_to_stderr():  # PyBullet's EGL plugin prints to stdout; keep the table clean
        f: Callable[[], list[dict[str, Any]]] = getattr(importlib.import_module(mod), fn)
        return f()


def main() -> int:
    import os

    from replay.log.provenance import calibrate

    rows: list[dict[str, Any]] = []
    failed = []
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    cal0 = calibrate()["median_ms"]
    for mod, fn in SUITES:
        print(f"running {mod}.{fn} ...", file=sys.stderr, flush=True)
        try:
            rows.extend(_run(mod, fn))
        except Exception:  # a broken suite is reported, the others still run
            failed.append(mod)
            traceback.print_exc()
    cal1 = calibrate()["median_ms"]
    rows.append({"name": "machine_calibration_ms", "value": (cal0 + cal1) / 2.0,
                 "unit": f"ms (the budgets' calibration workload, median of 30, before / after "
                         f"the run: {cal0:.2f} / {cal1:.2f}; the machine's speed)"})
    head = (f"stibvs bench, {time.strftime('%Y-%m-%d %H:%M')}, {platform.machine()}, "
            f"{platform.processor() or platform.platform()}, {os.cpu_count()} CPUs, "
            f"load average {load0:.1f} at the start and {os.getloadavg()[0]:.1f} at the end, "
            f"{time.perf_counter() - t0:.0f} s")
    width = max((len(r["name"]) for r in rows), default=10)
    lines = [head, "", f"{'name':<{width}}  {'value':>12}  unit", "-" * (width + 22)]
    for r in rows:
        v = r["value"]
        small = isinstance(v, float) and v != 0.0 and abs(v) < 0.01
        vs = (f"{v:12.3e}" if small else f"{v:12.3f}") if isinstance(v, float) else f"{v!s:>12}"
        lines.append(f"{r['name']:<{width}}  {vs}  {r['unit']}")
    if failed:
        lines.append(f"\nFAILED suites: {', '.join(failed)}")
    text = "\n".join(lines)
    print(text)
    (ROOT / "bench-results.json").write_text(json.dumps(rows, indent=1) + "\n")
    (ROOT / "bench-results.txt").write_text(text + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
