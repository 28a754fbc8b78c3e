"""``stibvs-record --json`` in a real process: PyBullet's C code prints to stdout, and the
command must still print exactly one JSON object there."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_json_stdout_is_one_object(tmp_path: Path) -> None:
    out = tmp_path / "j.mcap"
    proc = subprocess.run(
        [sys.executable, "-m", "sim_recorder.cli", "--scenario",
         "paper", "--width", "160", "--steps", "5",
         "-o", str(out), "--json"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    js = json.loads(proc.stdout)
    assert js["steps"] == 5 and js["log"] == str(out) and out.exists()
    assert js["calls"] == js["vta_calls"] and 0 <= js["uncertified_skips"] <= js["skips"]
    assert 0.0 <= js["certified_steps_share"] <= 1.0
