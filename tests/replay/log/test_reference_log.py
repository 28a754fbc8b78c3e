"""The shipped reference log opens with rosbags and replays to the same decisions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader

REF = Path(__file__).resolve().parents[3] / "datasets" / "logs" / "paper-self-320.mcap"


def test_reference_log_opens_with_anyreader() -> None:
    with AnyReader([REF]) as reader:
        n = sum(1 for _ in reader.messages())
        topics = {c.topic for c in reader.connections}
    assert n > 1000 and {"/camera/image/compressed", "/stibvs/plan"} <= topics


def test_reference_log_reproduces_through_the_command() -> None:
    """The real command in a subprocess: stdout must be exactly one JSON object."""
    out = subprocess.run([sys.executable, "-m", "replay.cli.main", str(REF), "--policy", "self",
                          "--json", "--expect-reproduce"], capture_output=True, text=True,
                         timeout=300)
    js = json.loads(out.stdout)
    assert out.returncode == 0, out.stderr[-2000:]
    assert js["reproduced"] is True and js["steps"] == 170 and js["vta_calls"] == 158
