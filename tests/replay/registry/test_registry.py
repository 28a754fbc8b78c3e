"""The generic registry, the policy names, and the typed reproduction verdict."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from replay.errors import ConfigError
from replay.policy import POLICIES, PolicySpec, parse_policy
from replay.registry import Registry
from replay.runs.reproduce import Differs, ReproductionSink
from replay.types import Decision, Event, EventKind, Observation, StepRecord

ONE_SCAN = """
import importlib.metadata as md
from replay.registry import Registry, installed_points

groups = sorted({ep.group for dist in md.distributions() for ep in dist.entry_points})
assert "console_scripts" in groups
for g in groups:
    assert installed_points(g) == list(md.entry_points(group=g)), g

def fail(**kw):
    raise AssertionError("scanned twice")

md.entry_points = md.distributions = fail  # the scan is done: no registry reads again
assert installed_points("stibvs.no-such-group") == []
assert Registry("thing", "stibvs.another-group").names() == []
print("ok")
"""


def test_installed_points_are_the_stdlib_ones_from_one_scan() -> None:
    # in a fresh process: pytest moves sys.path around, which changes the order of a scan
    out = subprocess.run([sys.executable, "-c", ONE_SCAN], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


def test_lazy_builtin_is_imported_on_first_use_only() -> None:
    reg: Registry[object] = Registry("thing", "stibvs.no-such-group")
    reg.add("json", "json:dumps", "the json encoder")
    reg.add("missing", "no_such_module_xyz:f", "never importable")
    assert reg.names() == ["json", "missing"]
    assert [x.description for x in reg.listing()] == ["the json encoder", "never importable"]
    import json

    assert reg.get("json") is json.dumps
    with pytest.raises(ConfigError, match=r"thing 'missing' \(no_such_module_xyz:f\) failed"):
        reg.get("missing")
    with pytest.raises(ConfigError, match="'other' is not installed"):
        reg.get("other")
    with pytest.raises(ConfigError, match="registered twice"):
        reg.add("json", "json:loads", "again")


def test_help_lists_policies_without_importing_the_stack() -> None:
    code = ("import sys; import replay.config.scenario as s; from replay.policy import "
            "POLICIES; from replay.tracker import TRACKERS; POLICIES.listing(); "
            "TRACKERS.listing(); s.validate_policy('fixed:3', 'x'); "
            "print([m for m in ('cv2', 'casadi', 'replay.stack.policies') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_policy_names() -> None:
    assert POLICIES.names()[:4] == ["periodic", "self", "self-first", "fixed:K"]
    assert parse_policy("fixed:3", "x") == PolicySpec("fixed:K", 3)
    assert str(parse_policy("fixed:3", "x")) == "fixed:3"
    assert str(parse_policy("self", "x")) == "self"
    for bad in ("fixed:0", "fixed", "fixed:K", "self:2", "sel", 3, None):
        with pytest.raises(ConfigError, match="is not a policy"):
            parse_policy(bad, "--policy")


def test_event_text_is_the_log_text() -> None:
    assert str(Event(EventKind.BAD_IMAGE, "frame 3")) == "bad_image: frame 3"
    assert str(Event("foreign")) == "foreign" and str(Event("odd", "")) == "odd: "
    assert Event.of("missing_frame").kind is EventKind.MISSING_FRAME
    assert Event.of("foreign").kind == "foreign"


class _Plant:
    def __init__(self, logged: StepRecord) -> None:
        self.logged = logged

    def recorded_command(self, k: int) -> np.ndarray:
        return self.logged.command


def _step(d: int, ties: int) -> StepRecord:
    dec = Decision(d=d, policy="self", certified=True, ties=ties)
    return StepRecord(k=4, t_ns=0, triggered=True, command=np.zeros(6), decision=dec)


@pytest.mark.parametrize("ties", [0, 1])
def test_a_different_d_is_a_tie_only_with_a_margin_near_zero(ties: int) -> None:
    sink = ReproductionSink(_Plant(_step(3, ties)), strict=True)  # type: ignore[arg-type]
    sink.add_step(_step(2, 0), Observation(4, 0))
    c = sink.cmp
    if ties:
        assert c.tie_at_step == 4 and c.diverged_at_step is None
    else:
        assert c.diverged_at_step == 4 and c.divergence_kind is Differs.D
        assert c.to_dict()["divergence_kind"] == "d"
