"""The topic map's twist and pose topics on bags made here (replay/plants/bags/synth.py with
``truth``: the camera's true pose and body twist along its drawn path): the received
twist reaches the trace, the replay's JSON and the audits' residuals; the poses give
ground truth (the true projection, the achieved twist), from a stated target pose or from
PnP on the goal frame; a planted actuation error shows."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from replay.cli.main import main
from replay.log import open_log
from replay.plants.bags.synth import camera_twists, poses, write_bag
from replay.se3 import inv
from replay.stack.model import nominal_step
from verify.audits.paper import audit_assumption, audit_lemma2, one_step_residuals
from verify.history import AuditInput
from verify.load import load_history

FRAMES = 20


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("truthbags")
    return {"exact": write_bag(d / "exact", "ros2-mcap", "pinhole", "mono8", True, FRAMES,
                               truth=True),
            "scaled": write_bag(d / "scaled", "ros2-mcap", "pinhole", "mono8", True, FRAMES,
                                truth=True, twist_scale=0.8)}


def _replay(bag: Path, out: Path, topic_map: str | None = None) -> dict[str, Any]:
    """``stibvs-replay BAG --policy periodic ... --json`` writing the trace ``out``."""
    argv = [str(bag), "--topic-map", topic_map or f"{bag}.topics.toml", "--tracker", "aruco",
            "--desired-from-frame", "-1", "--policy", "periodic", "-o", str(out), "--json"]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return dict(json.loads(buf.getvalue()))


@pytest.fixture(scope="module")
def traces(bags: dict[str, Path]) -> dict[str, tuple[Path, dict[str, Any]]]:
    """The trace of each bag and the replay's JSON."""
    out = {}
    for name, bag in bags.items():
        trace = bag.parent / f"{name}.trace.mcap"
        out[name] = (trace, _replay(bag, trace))
    return out


def _true_twists() -> list[np.ndarray]:
    return camera_twists([inv(t) for t in poses(FRAMES)])


def test_received_twist_in_the_trace_and_the_json(
        traces: dict[str, tuple[Path, dict[str, Any]]]) -> None:
    trace, d = traces["exact"]
    cd = d["command_diff"]
    assert cd["steps"] == FRAMES and 0.0 < cd["median"] <= cd["max"]
    assert any("received input from /cam/twist" in n for n in d["notes"])
    assert isinstance(d["final_error_px_truth"], float)
    recs = [s.record for s in open_log(trace).iter_steps()]
    for rec, v in zip(recs, _true_twists(), strict=True):
        assert rec.received is not None
        np.testing.assert_allclose(rec.received, v, atol=1e-12)
    # the replay's own commands are not the received ones (a shadow replay)
    diffs = [np.abs(r.command - r.received).max() for r in recs if r.received is not None]
    assert max(diffs) == pytest.approx(cd["max"])


def test_pose_topic_gives_truth_from_a_stated_target(
        traces: dict[str, tuple[Path, dict[str, Any]]]) -> None:
    """The true projection of the stated target through the true camera poses agrees with
    the tracker on the drawn frames (0.3 px corners, the PnP-free truth)."""
    reader = open_log(traces["exact"][0])
    assert reader.meta["truth_source"].startswith("camera poses of /cam/pose, target pose "
                                                  "from [target]")
    recs = [s.record for s in reader.iter_steps()]
    assert all(r.truth is not None for r in recs)
    gaps = [np.abs(r.track.features - r.truth.features).max()  # type: ignore[union-attr]
            for r in recs if r.track is not None and r.track.ok]
    assert len(gaps) == FRAMES and max(gaps) < 0.5
    # the achieved twist of the poses is the path's true twist (up to the quaternions)
    for r, v in zip(recs[:-1], _true_twists(), strict=False):
        assert r.applied is not None and r.applied.achieved is not None
        np.testing.assert_allclose(r.applied.achieved, v, atol=1e-9)


def test_pnp_target_when_the_map_states_none(bags: dict[str, Path], tmp_path: Path) -> None:
    bag = bags["exact"]
    text = Path(f"{bag}.topics.toml").read_text()
    tm = tmp_path / "map.toml"
    tm.write_text(text[:text.index("[target]")])
    _replay(bag, tmp_path / "p.mcap", str(tm))
    recs = [s.record for s in open_log(tmp_path / "p.mcap").iter_steps()]
    meta = open_log(tmp_path / "p.mcap").meta["truth_source"]
    assert "by PnP on frame 19" in meta
    gaps = [np.abs(r.track.features - r.truth.features).max()  # type: ignore[union-attr]
            for r in recs if r.track is not None and r.truth is not None]
    assert len(gaps) == FRAMES and max(gaps) < 1.0


def _without_received(inp: AuditInput) -> AuditInput:
    recs = tuple(dataclasses.replace(r, received=None) for r in inp.records)
    return dataclasses.replace(inp, records=recs)


def test_residual_audit_uses_the_received_twist(
        traces: dict[str, tuple[Path, dict[str, Any]]]) -> None:
    ld = load_history(traces["exact"][0])
    inp = ld.input
    assert inp.received is not None and "received (/cmd/received) at 20 of 20" in inp.input_source
    assert any("ground truth: camera poses of /cam/pose" in n for n in ld.notes)
    s, sc = inp.truth_features, inp.scenario
    assert s is not None
    vec, _ = one_step_residuals(inp, s, np.broadcast_to(inp.z_star, (inp.steps, 4)))
    want = s[4] - nominal_step(s[3], inp.received[3], inp.z_star, sc.camera.focal_px, sc.mpc.dt)
    np.testing.assert_allclose(vec[3], want, atol=1e-9)
    got = audit_assumption(inp)
    assert "inputs: received" in got.source and "target pose from [target]" in got.source
    shadow = audit_assumption(_without_received(inp))  # the replay's own commands instead
    assert got.numbers["p50_residual_px"] < 0.2 * shadow.numbers["p50_residual_px"]
    # Lemma 2 predicts with the received inputs too: the open-loop errors are the model's
    lem, lem_shadow = audit_lemma2(inp), audit_lemma2(_without_received(inp))
    assert lem.numbers["max_ratio"] < lem_shadow.numbers["max_ratio"]


def test_planted_actuation_error_shows(traces: dict[str, tuple[Path, dict[str, Any]]]) -> None:
    """The robot received 0.8 of the motion it made: the achieved / received gain is 1/0.8,
    the actuation part of the residual split grows, and so do the residuals of model (5)
    with the true depths (with z*, the depth-model error dominates and the 0.8 happens to
    offset part of it); with the exact twist the gain is 1 and the actuation part 0."""
    inp = {n: load_history(traces[n][0]).input for n in ("exact", "scaled")}
    exact, scaled = (audit_assumption(inp[n]).numbers for n in ("exact", "scaled"))
    assert exact["actuation_gain"] == pytest.approx(1.0, abs=1e-6)
    assert scaled["actuation_gain"] == pytest.approx(1.25, abs=1e-6)
    assert exact["actuation_err_p99_px"] < 1e-6 < 1.0 < scaled["actuation_err_p50_px"]
    true_z = {}
    for n, i in inp.items():
        assert i.truth_features is not None and i.truth_depths is not None
        true_z[n] = float(np.nanmedian(one_step_residuals(i, i.truth_features, i.truth_depths)[1]))
    assert true_z["scaled"] > 5 * true_z["exact"]
