"""build_report: two short logs of one scenario under two policies, reported locally and
on a Dask LocalCluster; tables, figures, page and the equality of both runs.

The logs are real recordings (``sim_recorder.record``) when the recorder produces MPC
solves; otherwise synthetic logs (the nominal model (5) under a clipped IBVS law, frames
drawn by ``replay.stack.tracking.synth``) written with the same :class:`LogWriter`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from replay.config.scenario import Scenario, dump_toml, load_scenario
from replay.log import LogWriter
from replay.plants import synthetic as synth
from replay.stack.model import interaction_matrix, predict
from replay.stack.scene import build_scene
from replay.stack.trigger import TriggerPolicy
from replay.types import F64, Applied, Plan, StepRecord, TrackResult, Truth
from verify.energy import compute_stats
from verify.load import load_history
from verify.report import ReportResult, build_report, json_summary

ROOT = Path(__file__).resolve().parents[2]
POLICIES = ("periodic", "self")
STEPS = 25
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _scenario() -> Scenario:
    from replay.config.scenario import scaled

    sc = scaled(load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml"), 160)
    return sc.replace(run={"steps": STEPS}, trigger={"policy": "periodic"})


def _plan(sc: Scenario, z: F64, s: F64) -> Plan:
    """The clipped IBVS law ``V = -2 L^+ (s - s*)`` held over the horizon, states by (5)."""
    m, s_star = sc.mpc, np.asarray(sc.target.desired_features)
    v = -2.0 * np.linalg.pinv(interaction_matrix(s, z, sc.camera.focal_px)) @ (s - s_star)
    inputs = np.tile(np.clip(v, -np.asarray(m.v_max), np.asarray(m.v_max)), (m.horizon, 1))
    states = predict(s, inputs, z, sc.camera.focal_px, m.dt)
    e = states - s_star
    term = float(m.p * e[-1] @ e[-1])
    cost = float(m.q * np.sum(e[:-1] ** 2) + 0.1 * np.sum(inputs**2)) + term
    return Plan(inputs=inputs, states=states, cost=cost, cost_nominal=cost, success=True,
                status="ok", iterations=1, solve_ms=5.0, cpu_ms=5.0, terminal_active=False,
                terminal_met=term <= sc.trigger.alpha_ef, terminal_value=term)


def _write_synthetic(sc: Scenario, out: Path) -> None:
    """A synthetic log of ``sc`` under its policy: (5) exact plus 0.05 px noise."""
    z = np.asarray(build_scene(sc).z_star, dtype=float)
    rng = np.random.default_rng(0)
    policy = TriggerPolicy(sc.trigger.policy, sc, z)
    cam = sc.camera
    meta = {"scenario_toml": dump_toml(sc.to_dict()), "scenario": sc.name,
            "policy": sc.trigger.policy, "plant": "synthetic"}
    s = np.asarray(sc.target.initial_features, dtype=float)
    with LogWriter(out, meta=meta, width=cam.width, height=cam.height,
                   focal_px=cam.focal_px) as w:
        k_i, d, plan = 0, 0, None
        for k in range(sc.run.steps):
            extra: dict[str, Any] = {}
            if plan is None or k - k_i >= d:
                k_i, plan = k, _plan(sc, z, s)
                dec = policy.decide(plan)
                d = dec.d
                extra = {"track": TrackResult(features=s.copy(), valid=(True,) * 4,
                                              status="ok", ms=2.0),
                         "measured": s.copy(), "depths": z.copy(), "plan": plan,
                         "decision": dec}
            v = plan.inputs[k - k_i]
            rec = StepRecord(k=k, t_ns=int(k * sc.mpc.dt * 1e9), triggered=k == k_i,
                             command=v.copy(), applied=Applied(achieved=v.copy(), power_w=5.0),
                             truth=Truth(features=s.copy(), depths=z.copy(), t_wc=np.eye(4),
                                         t_wt=np.eye(4)), **extra)
            w.add_step(rec, synth.render(s, radius=4.0, width=cam.width, height=cam.height))
            s = predict(s, v[None, :], z, cam.focal_px, sc.mpc.dt)[1] + rng.normal(0, 0.05, 8)


def _make_logs(d: Path) -> str:
    """Write one log per policy into ``d``; returns "real" or "synthetic"."""
    sc = _scenario()
    try:
        from sim_recorder.record import record

        for pol in POLICIES:
            res = record(sc.replace(trigger={"policy": pol}), d / f"{pol}.mcap")
            if res.result.mpc_solves == 0:
                raise RuntimeError("the recorder made no MPC solve")
        return "real"
    except Exception:  # recorder not finished: fall back to synthetic logs
        for p in d.glob("*.mcap*"):
            p.unlink()
        for pol in POLICIES:
            _write_synthetic(sc.replace(trigger={"policy": pol}), d / f"{pol}.mcap")
        return "synthetic"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("logs")
    _make_logs(d)
    (d / "ignored.mcap.partial").write_bytes(b"not a log")  # skipped in a directory
    return d


@pytest.fixture(scope="module")
def local(logs: Path, tmp_path_factory: pytest.TempPathFactory) -> ReportResult:
    calls: list[tuple[int, int]] = []
    res = build_report([logs], tmp_path_factory.mktemp("local"),
                       progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 2), (2, 2)]
    return res


@pytest.fixture(scope="module")
def cluster(logs: Path, tmp_path_factory: pytest.TempPathFactory) -> ReportResult:
    return build_report([logs], tmp_path_factory.mktemp("dask"), scheduler="local-cluster")


def _is_png(p: Path) -> bool:
    import matplotlib.image as mpimg

    return p.read_bytes()[:8] == PNG_MAGIC and mpimg.imread(p).ndim == 3


def test_page_and_figures(local: ReportResult) -> None:
    assert local.html.is_file()
    page = local.html.read_text()
    assert len(local.figures) == 2 * 5 + 3 + 1  # per log, comparison, energy
    for f in local.figures:
        assert _is_png(f.path), f.path
        assert f.path.relative_to(local.out_dir).as_posix() in page
    for name in ("lemma2", "assumption", "theorem1", "periodic", "self"):
        assert name in page


def test_tables_rows(local: ReportResult) -> None:
    logs, iv, au = (local.tables[k] for k in ("logs", "intervals", "audits"))
    assert list(logs["policy"]) == list(POLICIES)
    assert set(logs["scenario"]) == {"paper"}
    n_iv = [len(load_history(p).input.intervals) for p in logs["path"]]
    assert len(iv) == sum(n_iv) > 0
    assert list(iv.groupby("log", sort=True).size()) == n_iv
    assert len(au) == 2 * 7
    for name in ("logs", "intervals"):
        back = pd.read_parquet(local.out_dir / f"{name}.parquet")
        assert len(back) == len(local.tables[name])
        assert (local.out_dir / f"{name}.csv").is_file()
    assert (local.out_dir / "audits.csv").is_file()
    periodic = logs.iloc[0]
    assert periodic["vta_calls"] == periodic["steps"] == STEPS
    assert periodic["reduction"] == 0.0


def test_trigger_figure_counts_vta_calls(local: ReportResult) -> None:
    for a, tag in zip(local.analyses, local.tags, strict=True):
        vta = int(compute_stats(load_history(a.path).input.records)["vta_calls"])
        fig = next(f for f in local.figures if f.log == tag and f.kind == "trigger_instants")
        assert fig.data["ones"] == {a.policy: vta}
        assert a.summary["vta_calls"] == vta
    comp = next(f for f in local.figures if f.kind.endswith(":trigger_instants"))
    assert sorted(comp.data["ones"].values()) == sorted(a.summary["vta_calls"]
                                                        for a in local.analyses)


def test_json_summary(local: ReportResult) -> None:
    js = json.loads(json.dumps(json_summary(local), allow_nan=False))
    assert [x["policy"] for x in js["logs"]] == list(POLICIES)
    assert js["rows"]["logs"] == 2


def test_dask_matches_local(local: ReportResult, cluster: ReportResult) -> None:
    assert all(w.startswith("local:") for w in local.workers)
    assert cluster.workers and cluster.workers <= cluster.cluster_workers
    assert all(w.startswith("tcp://") for w in cluster.workers)
    for name, df in local.tables.items():
        pd.testing.assert_frame_equal(df, cluster.tables[name])


def test_expand_and_scheduler_errors(logs: Path, tmp_path: Path) -> None:
    from verify.errors import VerifyError
    from verify.report import expand_logs

    partial = logs / "ignored.mcap.partial"
    assert [p.name for p in expand_logs([logs])] == ["periodic.mcap", "self.mcap"]
    assert expand_logs([logs, partial])[-1] == partial  # named explicitly: kept
    with pytest.raises(VerifyError, match="no such log"):
        expand_logs([tmp_path / "missing.mcap"])
    with pytest.raises(VerifyError, match="no logs"):
        expand_logs([tmp_path])
    with pytest.raises(VerifyError, match="scheduler"):
        build_report([logs], tmp_path, scheduler="udp://x")
