"""Where a run came from: package versions, git revision, platform (log metadata)."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from replay.config.scenario import Scenario, dump_toml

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
    """The repository's HEAD (with "+dirty" when the tree has changes), or "unknown"."""
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return rev + ("+dirty" if dirty else "")


def run_meta(sc: Scenario, extra: dict[str, str] | None = None) -> dict[str, str]:
    """The metadata record of every log (recording or replay trace): the full scenario,
    its controller hash, the policy, tracker, back-end, seed, steps and the provenance;
    ``extra`` (plant facts, what a trace was made from) is added last."""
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
    }
    if sc.xi_model is not None:  # the model itself is in scenario_toml ([xi_model])
        meta["xi_model"] = sc.trigger.xi_model
        meta["xi_model_digest"] = sc.xi_model.digest()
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
