"""build_report: two short logs of one scenario under two policies, reported locally and
on a Dask LocalCluster; tables, figures, page and the equality of both runs.

The logs are real recordings of the PyBullet recorder (``sim_recorder.record``, 25 steps
at 160x120): a recorder fault fails these tests.
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from replay.config.scenario import Scenario, load_scenario, scaled
from sim_recorder.record import record
from verify.budget.energy import compute_stats
from verify.load import load_history
from verify.report.build import ReportResult, build_report, json_summary

ROOT = Path(__file__).resolve().parents[3]
POLICIES = ("periodic", "self")
STEPS = 25
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _scenario() -> Scenario:
    sc = scaled(load_scenario(ROOT / "datasets" / "scenarios" / "paper.toml"), 160)
    return sc.replace(run={"steps": STEPS}, trigger={"policy": "periodic"})


def _make_logs(d: Path) -> None:
    """Record one log per policy into ``d`` with the PyBullet recorder; a recorder that
    fails or makes no MPC solve fails the tests (no fallback)."""
    sc = _scenario()
    for pol in POLICIES:
        res = record(sc.replace(trigger={"policy": pol}), d / f"{pol}.mcap")
        assert res.result.mpc_solves > 0, f"the {pol} recording made no MPC solve"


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
    index = local.html.read_text()
    pages = {t: p.read_text() for t, p in local.pages.items()}
    assert sorted(pages) == sorted(local.tags)
    assert len(local.figures) == 2 * 5 + 3 + 1  # per log, comparison, energy
    for f in local.figures:
        assert _is_png(f.path), f.path
        assert f.script is not None and f.script.read_text().startswith("stibvsFigure(")
        rel = f.path.relative_to(local.out_dir).as_posix()
        assert (rel in index) if not f.log else (f"../{rel}" in pages[f.log])
    for tag in local.tags:
        assert f'href="logs/{tag}.html"' in index
    for name in ("lemma2", "assumption", "theorem1", "periodic", "self"):
        assert name in index
    assert (local.out_dir / "assets" / "plotly.min.js").stat().st_size > 1_000_000
    assert str(local.out_dir) not in index + "".join(pages.values())  # relative links only
    # no figure data on the index: it grows by one table row per log (2 MB = 100 logs x 20 kB)
    assert len(index.encode()) < 20_000 * len(local.tags)
    assert "stibvsFigure(" not in index


def test_report_json(local: ReportResult) -> None:
    doc = json.loads((local.out_dir / "report.json").read_text())
    assert doc["index"] == "index.html"
    assert [x["log"] for x in doc["logs"]] == local.tags
    paths = [doc["index"], *doc["assets"], *(p for v in doc["tables"].values() for p in v)]
    for x in [*doc["logs"], {"figures": doc["comparisons"], "thumbnails": {}}]:
        paths += [x["page"]] if "page" in x else []
        paths += [p for f in x["figures"] for p in (f["png"], f["interactive"])]
        paths += list(x["thumbnails"].values())
    assert len(paths) > 20
    for p in paths:
        assert not Path(p).is_absolute() and (local.out_dir / p).is_file(), p


def test_thumbnails_of_the_worst_intervals(local: ReportResult) -> None:
    for a in local.analyses:
        ratio = {int(r["k_i"]): r["lemma2_max_ratio"] for r in a.intervals}
        assert 0 < len(a.thumbs) <= 20
        shown = sorted(ratio[k] for k in a.thumbs)
        others = [v for k, v in ratio.items() if k not in a.thumbs and v == v]
        assert not others or min(shown) >= max(others)
        for p in a.thumbs.values():
            assert _is_png(local.out_dir / p)


def test_tables_rows(local: ReportResult) -> None:
    logs, iv, au = (local.tables[k] for k in ("logs", "intervals", "audits"))
    assert list(logs["policy"]) == list(POLICIES)
    assert set(logs["scenario"]) == {"paper"}
    n_iv = [len(load_history(p).input.intervals) for p in logs["path"]]
    assert len(iv) == sum(n_iv) > 0
    assert list(iv.groupby("log", sort=True).size()) == n_iv
    assert len(au) == 2 * 6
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
        ks, ds = fig.data["trigger_steps"][a.policy], fig.data["d_hist"][a.policy]
        assert sum(ds.values()) == len(ks) == vta  # the histogram of d counts every trigger
        assert sum(d * n for d, n in ds.items()) == a.summary["steps"] - ks[0]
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
    from verify.report.build import expand_logs

    partial = logs / "ignored.mcap.partial"
    assert [p.name for p in expand_logs([logs])] == ["periodic.mcap", "self.mcap"]
    assert expand_logs([logs, partial])[-1] == partial  # named explicitly: kept
    with pytest.raises(VerifyError, match="no such log"):
        expand_logs([tmp_path / "missing.mcap"])
    with pytest.raises(VerifyError, match="no logs"):
        expand_logs([tmp_path])
    with pytest.raises(VerifyError, match="scheduler"):
        build_report([logs], tmp_path, scheduler="udp://x")


def test_rebuild_takes_the_cache(logs: Path, local: ReportResult, tmp_path: Path) -> None:
    import shutil

    assert local.cached == 0
    folder = tmp_path / "report"
    shutil.copytree(local.out_dir, folder)  # the cache travels with the folder
    again = build_report([logs], folder)
    assert again.cached == 2 and again.workers == set()
    for name, df in local.tables.items():
        pd.testing.assert_frame_equal(df, again.tables[name])
    assert all(p.is_file() for p in again.pages.values())
    # another log at a cached log's path: its content differs, so it is analysed again
    moved = tmp_path / "logs"
    shutil.copytree(logs, moved)
    shutil.copyfile(moved / "self.mcap", moved / "periodic.mcap")
    third = build_report([moved], folder)
    assert third.cached == 1  # self.mcap unchanged; periodic.mcap's content changed
    assert [a.policy for a in third.analyses] == ["self", "self"]
    assert [a.path for a in third.analyses] == [str(moved / "periodic.mcap"),
                                               str(moved / "self.mcap")]


def test_policy_comparison_as_compare_writes_it(local: ReportResult, tmp_path: Path) -> None:
    from verify.analysis.compare import compare

    cmp = local.compared[local.analyses[0].scenario]
    assert [r.policy for r in cmp.rows] == list(POLICIES)
    compare([a.path for a in local.analyses], tmp_path)  # the command's own output
    pd.testing.assert_frame_equal(pd.read_csv(cmp.out_dir / "compare.csv"),
                                  pd.read_csv(tmp_path / "compare.csv"))
    assert _is_png(cmp.png)
    page = local.html.read_text(encoding="utf-8")
    assert "Policy comparison" in page and "compare.png" in page
