"""Where a run came from: package versions, git revision, platform, and the machine's
speed as the calibration workload measures it (log metadata).

The *calibration* times a fixed workload (:func:`calibration_workload`) on the machine
that makes a log, while it makes it; its median [ms] is the unit of the budgets' relative
time limits, so times recorded on one machine are compared with that machine's speed
(``calibration_median_ms``, ``calibration_min_ms``, ``calibration_max_ms``,
``calibration_reps`` in the metadata).
"""

from __future__ import annotations

import json
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from importlib import metadata
from importlib.resources import files
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from replay.config.scenario import Scenario, scenario_from_text
from replay.config.validate import dump_toml
from replay.errors import ConfigError
from replay.log.reader import LogReader

#: repetitions of the workload for a log's metadata (a fraction of a second)
CALIBRATION_REPS = 30
#: the same for a replay trace (about 50 ms: a replay of the paper log takes 2-3 s, and
#: the median of 8 moves by a few per cent against that of 30)
TRACE_CALIBRATION_REPS = 8
CALIBRATION_KEYS = ("median_ms", "min_ms", "max_ms", "reps")

PACKAGES = ("stibvs", "numpy", "casadi", "opencv-python-headless", "mcap", "rosbags", "pybullet",
            "pandas")


def versions() -> dict[str, str]:
    """Installed versions of the packages that decide a run's output."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def git_revision() -> str:
    """The HEAD of the git checkout this package runs from (with "+dirty" when the tree has
    changes), or "unknown" for an installed package (no checkout, or one that holds the
    package somewhere else than at its top level: a virtual environment inside a clone)."""
    pkg = Path(str(files("replay")))
    try:
        out = subprocess.run(["git", "rev-parse", "--show-prefix", "HEAD"], cwd=pkg,
                             capture_output=True, text=True, timeout=5, check=True).stdout
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=pkg, capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    lines = out.splitlines()
    if len(lines) != 2 or lines[0] != "replay/":
        return "unknown"
    return lines[1] + ("+dirty" if dirty else "")


def run_meta(sc: Scenario, extra: dict[str, str] | None = None,
             calibration_reps: int = CALIBRATION_REPS) -> dict[str, str]:
    """The metadata record of every log (recording or replay trace): the full scenario,
    its controller hash, the policy, tracker, back-end, seed, steps, the provenance and
    the calibration (``calibration_reps`` repetitions); ``extra`` (plant facts, what a
    trace was made from) is added last."""
    meta = {
        "scenario_toml": dump_toml(sc.to_dict()),
        "scenario": sc.name,
        "controller_hash": sc.controller_hash(),
        "policy": sc.trigger.policy,
        "tracker": sc.run.tracker,
        "backend": sc.mpc.backend,
        "seed": str(sc.run.seed),
        "steps": str(sc.run.steps),
        **provenance(),
        **calibration_meta(calibrate(calibration_reps)),
    }
    if sc.xi_model is not None:  # the model itself is in scenario_toml ([xi_model])
        meta["xi_model"] = sc.trigger.xi_model
        meta["xi_model_digest"] = sc.xi_model.digest()
    if sc.trigger.actuation == "plant":  # the plans' realised twists are on /stibvs/actuation
        meta["actuation"] = "plant"
    if sc.mpc.actuation == "plant":  # the OCP's map of each solve is on /stibvs/actuation/map
        meta["mpc_actuation"] = "plant"
    if sc.mpc.joint_rate_rows:  # the joint-rate maps are on /stibvs/actuation/rates
        meta["mpc_joint_rates"] = "plant"
    meta.update(extra or {})
    return meta


def provenance() -> dict[str, str]:
    """Metadata strings for a log: versions (JSON), git revision, platform, python."""
    return {
        "versions": json.dumps(versions(), sort_keys=True),
        "git_revision": git_revision(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "python": sys.version.split()[0],
    }


def calibration_workload(m: NDArray[np.float64]) -> float:
    """The fixed workload, single-threaded like the pipeline: 1000 small (8x6) numpy
    products (the size of the model's ops) and a 20000-step pure-python loop. No large
    matrix product: multithreaded BLAS on a shared machine spreads its time far beyond
    its median."""
    x = np.ones(6)
    for _ in range(1000):
        x = np.tanh(m.T @ (m @ x) * 0.1)
    acc = 0
    for i in range(20_000):
        acc += i * i % 7
    return float(x[0]) + acc


def calibrate(reps: int = CALIBRATION_REPS,
              clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Time :func:`calibration_workload` ``reps`` times (after one warm-up) with ``clock``
    [s]: median [ms] (the unit of the relative time limits), min, max [ms], the relative
    spread ``(max - min) / median`` and ``reps``."""
    a = np.random.default_rng(0).standard_normal((8, 6))
    calibration_workload(a)
    ts = []
    for _ in range(max(reps, 1)):
        t0 = clock()
        calibration_workload(a)
        ts.append((clock() - t0) * 1000.0)
    med = statistics.median(ts)
    return {"median_ms": med, "min_ms": min(ts), "max_ms": max(ts),
            "spread_rel": (max(ts) - min(ts)) / med if med > 0 else float("nan"),
            "reps": float(len(ts))}


def calibration_meta(cal: Mapping[str, float]) -> dict[str, str]:
    """A calibration as log metadata strings (``calibration_median_ms`` etc.)."""
    return {f"calibration_{k}": repr(float(cal[k])) for k in CALIBRATION_KEYS}


def logged_calibration(meta: Mapping[str, str]) -> dict[str, float] | None:
    """The calibration a log's metadata carries, or None (a log without one, or with an
    unreadable or non-positive median)."""
    try:
        cal = {k: float(meta[f"calibration_{k}"]) for k in CALIBRATION_KEYS}
    except (KeyError, ValueError):
        return None
    if not (np.isfinite(cal["median_ms"]) and cal["median_ms"] > 0):
        return None
    cal["spread_rel"] = (cal["max_ms"] - cal["min_ms"]) / cal["median_ms"]
    return cal


def logged_scenario(reader: LogReader) -> Scenario:
    """The scenario a log carries (validated like a file)."""
    text = reader.scenario_text
    if not text:
        raise ConfigError(f"{reader.path}: the log carries no scenario; pass --scenario")
    return scenario_from_text(text, f"{reader.path} (embedded scenario)")
