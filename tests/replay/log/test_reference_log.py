"""The shipped reference log opens with rosbags and replays to the same decisions.

The expected figures are read from the log itself (its steps, its triggered steps, its
message counts by our reader), not copied from an output."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader

from replay.log import open_log

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-320.mcap"


def test_reference_log_opens_with_anyreader() -> None:
    with AnyReader([REF]) as reader:
        n = sum(1 for _ in reader.messages())
        topics = {c.topic for c in reader.connections}
    ours = open_log(REF).topics
    assert topics == set(ours) and {"/camera/image/compressed", "/stibvs/plan"} <= topics
    assert n == sum(count for _, count in ours.values())


def test_reference_log_reproduces_through_the_command() -> None:
    """The real command in a subprocess: stdout must be exactly one JSON object."""
    out = subprocess.run([sys.executable, "-m", "replay.cli.main", str(REF), "--policy", "self",
                          "--json", "--expect-reproduce"], capture_output=True, text=True,
                         timeout=300)
    js = json.loads(out.stdout)
    assert out.returncode == 0, out.stderr[-2000:]
    records = [step.record for step in open_log(REF).iter_steps()]
    assert js["reproduced"] is True and js["steps"] == len(records)
    assert js["vta_calls"] == sum(1 for r in records if r.triggered)
    assert js["mpc_solves"] == sum(1 for r in records if r.plan is not None)
