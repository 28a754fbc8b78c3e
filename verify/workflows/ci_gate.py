"""The project's own CI gate (``make gate``, part of ``make test``): record a short
scenario with the PyBullet YouBot (the ``sim`` plant of the registry), replay it with the
same policy (it must reproduce the recording), and gate the recording against
``datasets/budgets/ci.toml``.

Writes ``out/ci/`` (the log, the trace, the JUnit XML and the Markdown summary; the
summary is appended to ``$GITHUB_STEP_SUMMARY`` when that is set). Exit 0 when within
budget and reproduced, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from replay.cli.common import EXIT_FAIL, EXIT_OK, guarded
from replay.config.scenario import load_scenario, scaled

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "out" / "ci"
STEPS, WIDTH = 60, 320


def run() -> int:
    from replay.plants.registry import make_plant
    from replay.runs.log import replay_log
    from replay.runs.record import record_run
    from verify.budget.gate import gate
    from verify.load import load_history

    OUT.mkdir(parents=True, exist_ok=True)
    sc = scaled(load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml"), WIDTH)
    sc = sc.replace(run={"steps": STEPS})
    log = OUT / "ci-self.mcap"
    rr = record_run(sc, log, make_plant("sim", sc), force=True)
    print(f"recorded {log}: {rr.result.steps} steps, {rr.result.vta_calls} VTA calls, "
          f"renderer {rr.renderer}")
    rep = replay_log(log, {}, plant="log", output=OUT / "ci-self.trace.mcap", force=True)
    print(f"replayed: reproduced = {rep.reproduced}, VTA calls {rep.result.vta_calls}")
    code = gate(ROOT / "datasets" / "budgets" / "ci.toml", [(log.name, load_history(log).input)],
                OUT / "junit.xml", OUT / "summary.md")
    text = (OUT / "summary.md").read_text(encoding="utf-8")
    print(text)
    step_summary = os.environ.get("GITHUB_STEP_SUMMARY")
    if step_summary:
        with open(step_summary, "a", encoding="utf-8") as fh:
            fh.write(text)
    if rep.reproduced is not True:
        print(f"ci gate: the replay did not reproduce the recording: {rep.comparison}")
        return EXIT_FAIL
    return EXIT_OK if code == 0 else EXIT_FAIL


if __name__ == "__main__":
    sys.exit(guarded("ci-gate", run))
