"""A machine without a C compiler: the replay of the reference log takes the pure paths
(the tracker in numpy and OpenCV, the MPC in CasADi's sqpmethod) and still reproduces the
recording, which the compiled kernels made: the tracker's features bit for bit, the MPC's
inputs and costs within the reproduction's tolerance."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from replay.log import open_log
from replay.runs.reproduce import TOL_ABS

ROOT = Path(__file__).resolve().parents[3]
LOG = ROOT / "datasets" / "logs" / "paper-self-320.mcap"


def test_the_reference_log_reproduces_without_a_compiler(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    env = {**os.environ, "CC": str(tmp_path / "no-cc"), "STIBVS_CACHE_DIR": str(cache)}
    trace = tmp_path / "trace.mcap"
    res = subprocess.run([sys.executable, "-m", "replay.cli.main", str(LOG), "--json",
                          "--expect-reproduce", "-o", str(trace)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    assert out["reproduced"] is True
    cmp = out["comparison"]
    assert cmp["compared_steps"] == 170 and cmp["max_feature_diff_px"] == 0.0
    assert cmp["max_input_diff"] <= TOL_ABS  # the CasADi path: within the tolerance
    statuses = {st.record.plan.status for st in open_log(trace).iter_steps()
                if st.record.plan is not None}
    assert statuses and not any("condensed sqp" in x for x in statuses), statuses
    assert not cache.exists() or not any(cache.glob("*.so"))  # nothing built, nothing loaded
