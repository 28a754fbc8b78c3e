"""A machine without a C compiler: the replay of the reference log takes the pure paths
(the tracker in numpy and OpenCV, the MPC in CasADi's sqpmethod) and reproduces the
recording, which the compiled kernels made: the tracker's features bit for bit, the MPC's
inputs and costs within the reproduction's tolerance, up to the first solve at which the
compiled path retried from its own SQP's point (a start the pure path does not have; on
this nonconvex OCP the two starts may reach different local minima there)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from replay.log import open_log

ROOT = Path(__file__).resolve().parents[3]
LOG = ROOT / "datasets" / "logs" / "paper-self-352.mcap"
RETRY = "from the condensed sqp's point"  # the compiled path's own retry (fast.py)


def test_the_reference_log_reproduces_without_a_compiler(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    env = {**os.environ, "CC": str(tmp_path / "no-cc"), "STIBVS_CACHE_DIR": str(cache)}
    trace = tmp_path / "trace.mcap"
    res = subprocess.run([sys.executable, "-m", "replay.cli.main", str(LOG), "--json",
                          "-o", str(trace)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    cmp = out["comparison"]
    logged = {st.k: st.record for st in open_log(LOG).iter_steps()}
    end = cmp["diverged_at_step"]
    if end is None:
        assert out["reproduced"] is True and cmp["compared_steps"] == len(logged)
    else:  # the first difference is at a solve the compiled path retried from its point
        plan = logged[end].plan
        assert plan is not None and RETRY in plan.status, (end, cmp["divergence"])
        assert cmp["divergence_kind"] == "inputs"
        # every earlier solve agrees within the tolerance
        assert cmp["compared_steps"] == end + 1 and cmp["compared_steps"] >= 30
    assert cmp["max_feature_diff_px"] == 0.0
    statuses = {st.record.plan.status for st in open_log(trace).iter_steps()
                if st.record.plan is not None}
    assert statuses and not any("condensed sqp" in x for x in statuses), statuses
    assert not cache.exists() or not any(cache.glob("*.so"))  # nothing built, nothing loaded
