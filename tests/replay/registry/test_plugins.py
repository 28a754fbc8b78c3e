"""Third-party plugins through entry points: a tiny package (a module and its
``*.dist-info`` with ``entry_points.txt``, as ``pip install`` leaves it) on the path of a
subprocess adds a policy and an audit that ``stibvs-replay`` and ``stibvs-verify`` use.
importlib.metadata discovers them: nothing calls ``register``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
REF = ROOT / "datasets" / "logs" / "paper-self-352.mcap"

PLUGIN = '''
"""A toy stibvs plugin."""
from dataclasses import dataclass

from verify.audits.result import AuditResult


@dataclass(frozen=True)
class EveryOther:
    """Trigger every other step: d = 2."""

    def choose(self, terms):
        return 2


def every_other(k, horizon):
    """Trigger every other step (d = 2)."""
    return EveryOther()


def audit_toy(inp):
    """A toy audit: the history has steps."""
    return AuditResult(name="toy", passed=inp.steps > 0, summary=f"{inp.steps} steps",
                       numbers={"steps": float(inp.steps)})


def broken(k, horizon):
    raise RuntimeError("never built")
'''

ENTRY_POINTS = '''
[stibvs.policies]
every-other = stibvs_toy:every_other
self = stibvs_toy:broken

[stibvs.audits]
toy-steps = stibvs_toy:audit_toy

[stibvs.trackers]
broken = stibvs_toy:no_such_attribute
'''


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    site = tmp_path_factory.mktemp("site")
    (site / "stibvs_toy.py").write_text(textwrap.dedent(PLUGIN))
    info = site / "stibvs_toy-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: stibvs-toy\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


def _run(site: Path, code: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=env, timeout=300, check=False)


REPLAY = "import sys; from replay.cli.main import main; sys.exit(main(sys.argv[1:]))"
VERIFY = "import sys; from verify.cli import main; sys.exit(main(sys.argv[1:]))"


def test_plugin_policy_from_the_replay_command(plugin_path: Path) -> None:
    help_text = _run(plugin_path, REPLAY, "--help").stdout
    assert "every-other" in help_text and "stibvs-toy" in help_text
    p = _run(plugin_path, REPLAY, str(REF), "--policy", "every-other", "--plant", "log",
             "--steps", "12", "--json")
    assert p.returncode == 0, p.stderr
    res = json.loads(p.stdout)
    assert res["policy"] == "every-other" and res["recorded_policy"] == "self"
    assert set(res["d_hist"]) == {"2"} and res["vta_calls"] == 6  # k = 0, 2, .., 10


def test_without_the_plugin_the_policy_is_unknown(tmp_path: Path) -> None:
    p = _run(tmp_path, REPLAY, str(REF), "--policy", "every-other", "--steps", "2")
    assert p.returncode == 2
    assert "'every-other' is not a policy" in p.stderr and "Traceback" not in p.stderr


def test_a_plugin_cannot_replace_a_builtin(plugin_path: Path) -> None:
    p = _run(plugin_path, REPLAY, str(REF), "--policy", "self", "--steps", "3", "--json")
    assert p.returncode == 0, p.stderr  # the toy's "self" (which raises) is ignored
    assert json.loads(p.stdout)["reproduced"] is True


def test_plugin_audit_from_the_verify_command(plugin_path: Path) -> None:
    assert "toy-steps" in _run(plugin_path, VERIFY, "audit", "--help").stdout
    p = _run(plugin_path, VERIFY, "audit", str(REF), "--only", "toy-steps", "--json")
    assert p.returncode == 0, p.stderr
    audits = json.loads(p.stdout)[str(REF)]
    assert {n for n, a in audits.items() if isinstance(a, dict) and "verdict" in a} == {
        "toy-steps"}
    assert audits["toy-steps"]["verdict"] == "pass"
    assert audits["toy-steps"]["numbers"]["steps"] > 0


def test_a_plugin_that_fails_to_load_is_one_line(plugin_path: Path) -> None:
    code = ("import sys; from replay.tracker import TRACKERS; from replay.errors import "
            "ConfigError\ntry:\n    TRACKERS.get('broken')\nexcept ConfigError as e:\n"
            "    print(e)")
    p = _run(plugin_path, code)
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("tracker 'broken' (stibvs_toy:no_such_attribute) failed to "
                               "load: AttributeError")
