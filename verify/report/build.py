"""``build_report``: audit many logs in parallel and write tables, figures and pages.

Each log is handled by the top-level, picklable :func:`report_task` in a worker:
:func:`analyse_log` (read the log, run the audits and the energy model, return plain
data: :class:`LogAnalysis`), then its figures (PNG and interactive) and the thumbnails
of its worst intervals, returned as file contents (so a remote worker needs to read the
log, not to write the report folder). Workers are local processes by default
(``ProcessPoolExecutor``, spawn, ``min(2, n)`` workers), a
``dask.distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True)`` for
``scheduler="local-cluster"``, or the Dask scheduler at ``scheduler="tcp://HOST:PORT"``.
``LogAnalysis.worker`` records where it ran (the Dask worker's address, or
``"local:<pid>"``). The parent writes each log's files and page
(:mod:`verify.report.page`) as it arrives, then the tables (``logs``, ``intervals``,
``audits``; CSV and Parquet), the comparison figures (their PNGs drawn by the local
workers, beside the tables), ``index.html``
(:mod:`verify.report.html`), ``report.json`` and ``assets/`` (plotly.js, once). Timings
of the report itself (audit tracking [ms], worker addresses) stay out of the tables, so
the tables are the same whichever way it ran. Each log is read once (its thumbnails come
from the audit tracking's pass), each result is kept in the report folder's cache
(:mod:`verify.report.cache`: a rebuilt report analyses only the logs that changed), and
each worker also makes the log's row of ``stibvs-verify compare``
(:func:`verify.analysis.compare.input_row`), from which the parent writes the policy comparison of
every scenario with several policies (:func:`policy_comparisons`).
"""


from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import math
import multiprocessing
import os
import shutil
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from replay.engine.summary import RunResult, SummaryAccumulator
from replay.types import F64, Cell, JsonDict, JsonValue, Observation, Row
from verify.analysis.compare import CompareRow, input_row, write_compare
from verify.audits.paper import feature_sources, one_step_residuals, phase_table, run_audits
from verify.audits.result import AuditResult
from verify.budget.energy import EnergyResult, energy, load_platform
from verify.errors import VerifyError
from verify.history import AuditInput
from verify.load import Loaded, load_history
from verify.report.cache import ReportCache
from verify.report.figs import (
    comparison_figures,
    render_log,
    safe_name,
    scenario_counts,
)
from verify.report.html import ASSETS, write_index
from verify.report.model import (
    AuditSummary,
    Comparison,
    LogAnalysis,
    ReportResult,
)
from verify.report.page import write_log_page
from verify.report.plots import feature_track, trigger_flags
from verify.report.thumbs import THUMB_WIDTH

if TYPE_CHECKING:  # Dask is an extra (stibvs[dist]), imported when a scheduler is asked for
    import distributed

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PLATFORM = ROOT / "datasets" / "platforms" / "laptop.toml"
NAN = float("nan")


def worker_address() -> str:
    """The Dask worker's address when run by one, else ``"local:<pid>"``."""
    if "distributed" in sys.modules:
        from distributed import get_worker

        try:
            return str(get_worker().address)
        except ValueError:
            pass
    return "local:" + str(os.getpid())


def analyse_log(path: str, platform: str | None = None) -> LogAnalysis:
    """Analyse the log at ``path`` with the energy model of ``platform`` (a platform
    file; default ``datasets/platforms/laptop.toml``)."""
    return analyse(load_history(path), platform)


def analyse(loaded: Loaded, platform: str | None = None) -> LogAnalysis:
    """:func:`analyse_log` of a log already read; with its row of ``stibvs-verify
    compare`` (the same audit results, ``platform`` or compare's default)."""
    path, inp = str(loaded.path), loaded.input
    audits = run_audits(inp)
    en = energy(inp.records, load_platform(platform or DEFAULT_PLATFORM), inp.scenario.mpc.dt)
    feats, src = feature_track(inp)
    lemma2 = _lemma2_rows(audits["lemma2"], src)
    sc = inp.scenario
    summary = _summary(inp, audits, en)
    summary.update({"audit_source": loaded.audit_source,
                    "truncated_at": loaded.truncated_at or "",
                    "plant": inp.meta.get("plant", "")})
    return LogAnalysis(
        path=str(Path(path)), scenario=sc.name, policy=_policy(inp), worker=worker_address(),
        summary=summary, audits={k: _audit_dict(v) for k, v in audits.items()},
        intervals=_intervals(inp, lemma2),
        arrays={"features": feats, "errors": feats - np.asarray(sc.target.desired_features),
                "feature_source": src, "flags": trigger_flags(inp),
                "truth_features": inp.truth_features if src != "ground truth" else None,
                "residuals": residuals(inp), "has_frames": loaded.audit_source == "tracked"},
        lemma2_rows=lemma2,
        scene={"dt": sc.mpc.dt, "goal": list(sc.target.desired_features),
               "u_bounds": list(sc.mpc.u_bounds), "v_bounds": list(sc.mpc.v_bounds),
               "xi_bar": sc.trigger.xi_bar, "size": (sc.camera.width, sc.camera.height)},
        energy=dict(en.breakdown), notes=list(en.notes),
        audit_ms_total=loaded.audit_ms_total,
        compare=input_row(inp, path, platform, audits))


def report_task(path: str, tag: str, platform: str | None = None) -> LogAnalysis:
    """The per-log task: read the log once (the audit tracking keeps every frame shrunk
    for the thumbnails), :func:`analyse`, then its figures and thumbnails
    (:func:`verify.report.figs.render_log`, kept as file contents in the result)."""
    loaded = load_history(path, small_width=THUMB_WIDTH)
    a = analyse(loaded, platform)
    render_log(a, tag, loaded.small_frames)
    return a


def _policy(inp: AuditInput) -> str:
    return inp.meta.get("policy") or inp.scenario.trigger.policy


def residuals(inp: AuditInput) -> dict[str, F64]:
    """One-step residual norms ``||s_{k+1} - f(s_k, V_k)||`` [px] per source, as the
    assumption audit computes them (NaN where a frame is lost)."""
    return {label: one_step_residuals(inp, feats, z)[1] for label, feats, z in feature_sources(inp)}


def _lemma2_rows(res: AuditResult, source: str) -> list[Row]:
    rows = [dict(r) for r in res.rows if r.get("source") == source]
    if not rows:  # e.g. tracking lost everywhere: fall back to any source
        rows = [dict(r) for r in res.rows]
    return rows


def _audit_dict(res: AuditResult) -> AuditSummary:
    return {"name": res.name, "passed": bool(res.passed), "verdict": res.verdict.value,
            "summary": res.summary,
            "numbers": {k: float(v) for k, v in res.numbers.items()},
            "steps": [int(k) for k in res.steps], "rows": len(res.rows),
            "source": res.source}


def _run_result(inp: AuditInput) -> RunResult:
    acc = SummaryAccumulator(inp.scenario, inp.z_star)
    for r in inp.records:
        acc.add_step(r, Observation(k=r.k, t_ns=r.t_ns))
    return acc.result()


def _summary(inp: AuditInput, audits: dict[str, AuditResult],
             en: EnergyResult) -> Row:
    """The logs-table row (see :class:`LogAnalysis`)."""
    rr = _run_result(inp)
    lem, asm = audits["lemma2"].numbers, audits["assumption"].numbers
    out: Row = {
        "scenario": inp.scenario.name, "policy": _policy(inp), "steps": int(rr.steps),
        "vta_calls": int(rr.vta_calls), "mpc_solves": int(rr.mpc_solves),
        "failed_solves": int(rr.failed_solves), "tracker_losses": int(rr.tracker_losses),
        "reduction": float(rr.reduction),
        "final_error_px_truth": float(rr.final_error_px_truth),
        "final_error_px_tracked": float(rr.final_error_px_tracked),
        "uncertified": int(rr.uncertified),
        "lemma2_violations": int(lem.get("violations", 0)),
        "lemma2_max_ratio": float(lem.get("max_ratio", NAN)),
        "assumption_violations": int(asm.get("count_over", 0)),
        "max_residual_px": float(asm.get("max_residual_px", NAN)),
        "recommended_xi_bar_px": float(asm.get("recommended_xi_bar_px", NAN)),
        "xi_bar_px": float(inp.scenario.trigger.xi_bar),
        **{f"{k}": float(v) for k, v in phase_table(inp).numbers.items()
           if k in ("transient_reduction", "converged_reduction", "enter_E_step")},
        "audits_passed": sum(1 for a in audits.values() if a.passed),
        "audits_total": len(audits),
        "platform": en.platform, "energy_total_j": en.total_j,
    }
    out.update({f"energy_{k}_j": float(v) for k, v in en.breakdown.items()})
    return out


def _intervals(inp: AuditInput, lemma2: list[Row]) -> list[Row]:
    """One row per trigger interval ``(k_i, d_i)``: certified, the (19) margin at the
    chosen d (logged terms), the plan's (9d) flag and the Lemma 2 max ratio over j."""
    ratios: dict[int, list[float]] = {}
    for r in lemma2:
        ratios.setdefault(int(r["k_i"]), []).append(float(r["ratio"]))
    rows: list[Row] = []
    for k_i, d_i in inp.intervals:
        rec = inp.records[k_i]
        dec, plan = rec.decision, rec.plan
        terms = dec.terms if dec is not None else None
        margin = float(terms.margin[d_i - 1]) if terms and 0 < d_i <= len(terms.margin) else NAN
        rs = ratios.get(k_i, [])
        rows.append({
            "k_i": int(k_i), "d_i": int(d_i),
            "certified": bool(dec.certified) if dec is not None else False,
            "margin_at_d": margin,
            "d_largest": int(dec.d_largest) if dec is not None else 0,
            "d_first": int(dec.d_first) if dec is not None else 0,
            "terminal_met": bool(plan.terminal_met) if plan is not None else False,
            "cost": float(plan.cost) if plan is not None else NAN,
            "lemma2_checked": len(rs), "lemma2_max_ratio": max(rs) if rs else NAN})
    return rows


# --- running the per-log tasks --------------------------------------------------------

Progress = Callable[[int, int], None]


def expand_logs(paths: Iterable[str | Path]) -> list[Path]:
    """Directories to their ``*.mcap`` files (sorted; ``*.mcap.partial`` only when named
    explicitly), files as given, duplicates dropped. :class:`VerifyError` when a path is
    missing or nothing is left."""
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.glob("*.mcap") if q.is_file())
        elif p.is_file():
            found = [p]
        else:
            raise VerifyError(f"{p}: no such log or directory")
        out.extend(q for q in found if q not in out)
    if not out:
        raise VerifyError("no logs to report on (a directory holds no *.mcap file)")
    return out


def _check_scheduler(scheduler: str | None) -> None:
    if scheduler in (None, "local", "local-cluster"):
        return
    if not str(scheduler).startswith("tcp://"):
        raise VerifyError(f"--scheduler {scheduler}: expected 'local', 'local-cluster' "
                          "or tcp://HOST:PORT")


#: called with (index, analysis) as each log's result arrives, in the parent
Collect = Callable[[int, LogAnalysis], None]
#: the logs to analyse: (index in the report, path, tag), consumed as they are submitted
Items = Iterable[tuple[int, str, str]]


def local_pool(workers: int = 2) -> ProcessPoolExecutor:
    """``workers`` spawned local processes (the report's analyses, then its figures)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(
        "spawn"))


def run_local(items: Items, platform: str | None, collect: Collect,
              workers: int = 2, pool: ProcessPoolExecutor | None = None) -> set[str]:
    """Run :func:`report_task` on ``items`` in ``pool`` (else ``workers`` spawned local
    processes of their own), submitting each item as ``items`` yields it (the next log's
    cache check overlaps the work); ``collect`` gets each result. The worker set is the
    addresses seen."""
    if pool is None:
        with local_pool(workers) as own:
            return run_local(items, platform, collect, workers, own)
    seen: set[str] = set()
    futs = {pool.submit(report_task, p, t, platform): i for i, p, t in items}
    for fut in as_completed(futs):
        a = fut.result()
        seen.add(a.worker)
        collect(futs[fut], a)
    return seen


@contextlib.contextmanager
def dask_client(scheduler: str) -> Iterator[distributed.Client]:
    """A Dask client for ``scheduler``: ``"local-cluster"`` (a ``LocalCluster`` of 2 worker
    processes, one thread each, waited for) or ``tcp://HOST:PORT``; closed with its cluster
    at the end. A one-line :class:`VerifyError` when Dask (``stibvs[dist]``) is missing."""
    try:
        import distributed
    except ImportError as err:
        raise VerifyError(f"--scheduler {scheduler}: Dask is not installed; install the "
                          f"extra: pip install 'stibvs[dist]' ({err})") from err
    cluster: distributed.LocalCluster | None = None
    if scheduler == "local-cluster":
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           dashboard_address=None)
    client = distributed.Client(cluster if cluster is not None else scheduler)
    try:
        if cluster is not None:
            client.wait_for_workers(2)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_dask(items: Items, scheduler: str, platform: str | None, collect: Collect
             ) -> set[str]:
    """Run :func:`report_task` on ``items`` on a Dask cluster (``"local-cluster"`` or
    ``tcp://...``), submitting each as ``items`` yields it; ``collect`` gets each result.
    Returns the scheduler's workers (``client.scheduler_info()["workers"]``)."""
    with dask_client(scheduler) as client:
        import distributed  # installed: dask_client said so

        workers = set(client.scheduler_info()["workers"])
        index = {}
        for i, p, t in items:
            fut = client.submit(report_task, p, t, platform=platform, pure=False)
            index[fut.key] = (i, fut)
        for fut in distributed.as_completed([f for _, f in index.values()]):
            collect(index[fut.key][0], fut.result())
            fut.release()
        workers |= set(client.scheduler_info()["workers"])
    return workers


# --- tables ---------------------------------------------------------------------------


def log_tag(i: int, path: str | Path) -> str:
    """A unique short name of the i-th log: ``NN_<file stem>``."""
    return f"{i:02d}_{Path(path).name.removesuffix('.partial').removesuffix('.mcap')}"


def make_tables(analyses: Sequence[LogAnalysis]) -> dict[str, pd.DataFrame]:
    """``logs`` (one row per log), ``intervals`` (per log and trigger interval) and
    ``audits`` (per log and audit: name, passed, summary, numbers as JSON)."""
    import json

    logs: list[Row] = []
    intervals: list[Row] = []
    audits: list[Row] = []
    for i, a in enumerate(analyses):
        key = {"log": log_tag(i, a.path), "scenario": a.scenario, "policy": a.policy}
        logs.append({**key, "path": a.path,
                     **{k: v for k, v in a.summary.items() if k not in key}})
        intervals.extend({**key, **r} for r in a.intervals)
        for name, d in a.audits.items():
            nums = {k: (None if math.isnan(v) else v) for k, v in d["numbers"].items()}
            audits.append({**key, "audit": name, "passed": d["passed"],
                           "summary": d["summary"], "source": d["source"],
                           "violating_steps": len(d["steps"]),
                           "numbers": json.dumps(nums, sort_keys=True)})
    cols = ["log", "scenario", "policy", "k_i", "d_i", "certified", "margin_at_d",
            "d_largest", "d_first", "terminal_met", "cost", "lemma2_checked",
            "lemma2_max_ratio"]
    return {"logs": pd.DataFrame(logs),
            "intervals": pd.DataFrame(intervals, columns=cols) if not intervals
            else pd.DataFrame(intervals),
            "audits": pd.DataFrame(audits)}


def write_tables(tables: dict[str, pd.DataFrame], out_dir: Path) -> dict[str, list[Path]]:
    """``<name>.csv`` for every table, ``<name>.parquet`` for logs and intervals."""
    out: dict[str, list[Path]] = {}
    for name, df in tables.items():
        paths = [out_dir / f"{name}.csv"]
        df.to_csv(paths[0], index=False)
        if name in ("logs", "intervals"):
            paths.append(out_dir / f"{name}.parquet")
            df.to_parquet(paths[1], index=False)
        out[name] = paths
    return out


# --- the report -----------------------------------------------------------------------


@dataclass
class _Batch:
    """The logs of one report as they are checked against the cache and arrive: each
    log's files and page are written when it arrives (from a worker or the cache)."""

    out_dir: Path
    logs: list[str]
    tags: list[str]
    cache: ReportCache
    progress: Progress | None
    keys: list[str] = field(default_factory=list)  # per log, filled as they are checked
    got: dict[int, LogAnalysis] = field(default_factory=dict)
    pages: dict[str, Path] = field(default_factory=dict)  # tag -> its page
    cached: list[int] = field(default_factory=list)  # the logs the cache had

    def todo(self) -> Iterator[tuple[int, str, str]]:
        """The logs the cache misses, checked one at a time as they are consumed (the
        hits are collected here)."""
        for i, (path, tag) in enumerate(zip(self.logs, self.tags, strict=True)):
            self.keys.append(self.cache.key(path, tag))
            hit = self.cache.get(self.keys[i])
            if hit is None:
                yield i, path, tag
                continue
            hit.path = path
            if hit.compare is not None:
                hit.compare = dataclasses.replace(hit.compare, log=path)
            self.cached.append(i)
            self._collect(i, hit)

    def arrived(self, i: int, a: LogAnalysis) -> None:
        """A worker's result: into the cache, then collected."""
        self.cache.put(self.keys[i], a)
        self._collect(i, a)

    def _collect(self, i: int, a: LogAnalysis) -> None:
        for rel, data in a.files.items():
            dest = self.out_dir / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
        a.files.clear()
        a.figures = [f.moved(self.out_dir) for f in a.figures]
        self.pages[self.tags[i]] = write_log_page(self.out_dir, a, self.tags[i], a.figures)
        self.got[i] = a
        if self.progress is not None:
            self.progress(len(self.got), len(self.logs))


def build_report(paths: list[Path], out_dir: Path, scheduler: str | None = None,
                 progress: Progress | None = None,
                 platform: str | Path | None = None) -> ReportResult:
    """Analyse every log of ``paths`` (directories expand to their ``*.mcap``) in
    parallel (see the module docstring for ``scheduler``), then write the tables,
    figures, pages and ``report.json`` into ``out_dir``. ``progress(done, total)`` is
    called per finished log; ``platform`` is the energy model's platform file."""
    _check_scheduler(scheduler)
    logs = [str(p) for p in expand_logs(paths)]
    tags = [log_tag(i, p) for i, p in enumerate(logs)]
    plat = None if platform is None else str(platform)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    batch = _Batch(out_dir, logs, tags, ReportCache(out_dir, plat), progress)
    items = batch.todo()
    first = next(items, None)  # a report taken whole from the cache starts no worker
    workers: set[str] = set()
    cluster: set[str] = set()
    local = first is not None and scheduler in (None, "local")
    # the local workers draw the comparison figures too, once the analyses are in
    with contextlib.ExitStack() as stack:
        pool = (stack.enter_context(local_pool(min(2, len(logs) - len(batch.cached))))
                if local else None)
        if pool is not None and first is not None:
            workers = run_local(itertools.chain([first], items), plat, batch.arrived,
                                pool=pool)
            cluster = set(workers)
        elif first is not None:
            cluster = run_dask(itertools.chain([first], items), str(scheduler), plat,
                               batch.arrived)
            workers = {a.worker for i, a in batch.got.items() if i not in batch.cached}
        got, pages, cached = batch.got, batch.pages, batch.cached
        analyses = [got[i] for i in range(len(logs))]
        drawing = comparison_figures(analyses, tags, out_dir / "figures",
                                     None if pool is None else pool.submit)
        tables = make_tables(analyses)
        files = write_tables(tables, out_dir)
        copy_assets(out_dir)
        cross = drawing()
    compared = policy_comparisons(analyses, out_dir / "compare")
    index = write_index(out_dir, analyses, tags, tables["logs"].to_dict("records"), cross,
                        scenario_counts(analyses), compared)
    figs = [f for a in analyses for f in a.figures] + cross
    res = ReportResult(out_dir, index, tables, figs, workers, cluster, analyses, tags,
                       scheduler or "local", files, pages, cached=len(cached),
                       compared=compared)
    write_json_index(res)
    return res


def policy_comparisons(analyses: Sequence[LogAnalysis], out_dir: Path
                       ) -> dict[str, Comparison]:
    """For each scenario with logs of two policies or more: its comparison written by
    :func:`verify.analysis.compare.write_compare` into ``out_dir/<scenario>/`` (the rows the
    workers made with :func:`verify.analysis.compare.input_row`)."""
    by: dict[str, list[CompareRow]] = {}
    for a in analyses:
        if a.compare is not None:
            by.setdefault(a.scenario, []).append(a.compare)
    out = {}
    for name, rows in by.items():
        if len({r.policy for r in rows}) < 2:
            continue
        folder = out_dir / safe_name(name)
        out[name] = Comparison(name, write_compare(rows, folder), folder)
    return out


def copy_assets(out_dir: Path) -> None:
    """``assets/``: plotly.min.js (from the plotly wheel, once), report.js, report.css."""
    from verify.report.interactive import plotly_js

    dest = out_dir / "assets"
    dest.mkdir(parents=True, exist_ok=True)
    for src in (plotly_js(), ASSETS / "report.js", ASSETS / "report.css"):
        target = dest / src.name
        if not target.exists() or target.stat().st_size != src.stat().st_size:
            shutil.copyfile(src, target)


def write_json_index(res: ReportResult) -> Path:
    """``report.json``: the pages, figures (PNG and interactive), thumbnails and tables,
    every path relative to the report folder."""
    def rel(p: Path | None) -> str | None:
        return None if p is None else p.relative_to(res.out_dir).as_posix()

    def figs(tag: str) -> list[JsonValue]:
        return [{"kind": f.kind, "png": rel(f.path), "interactive": rel(f.script)}
                for f in res.figures if f.log == tag]

    logs = [{"log": t, "page": rel(res.pages.get(t)), "path": a.path,
             "scenario": a.scenario, "policy": a.policy,
             "audits": {k: bool(d["passed"]) for k, d in a.audits.items()},
             "figures": figs(t), "thumbnails": {str(k): v for k, v in a.thumbs.items()}}
            for a, t in zip(res.analyses, res.tags, strict=True)]
    compare = {name: {"folder": rel(c.out_dir), "png": rel(c.png)}
               for name, c in res.compared.items()}
    doc = {"format": 1, "index": rel(res.html), "logs": logs, "comparisons": figs(""),
           "policy_comparisons": compare,
           "tables": {k: [rel(p) for p in v] for k, v in res.files.items()},
           "assets": sorted(rel(p) or "" for p in (res.out_dir / "assets").iterdir())}
    path = res.out_dir / "report.json"
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return path


def _plain(x: Cell | np.generic) -> JsonValue:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _plain(x.item())
    return x


def json_summary(result: ReportResult) -> JsonDict:
    """Plain JSON data for ``--json``: the page, the table files, one summary per log
    (NaN as null), the audit verdicts, the figures and the workers."""
    logs: list[JsonValue] = []
    for a, t in zip(result.analyses, result.tags, strict=True):
        logs.append({"log": t, "path": a.path, "worker": a.worker,
                     **{k: _plain(v) for k, v in a.summary.items()},
                     "audits": {k: bool(d["passed"]) for k, d in a.audits.items()}})
    return {"out_dir": str(result.out_dir), "html": str(result.html),
            "scheduler": result.scheduler,
            "tables": {k: [str(p) for p in v] for k, v in result.files.items()},
            "rows": {k: len(v) for k, v in result.tables.items()},
            "figures": [str(f.path) for f in result.figures],
            "pages": {k: str(v) for k, v in result.pages.items()},
            "report_json": str(result.out_dir / "report.json"),
            "workers": [*sorted(result.workers)], "cached": result.cached,
            "policy_comparisons": {k: str(c.out_dir) for k, c in result.compared.items()},
            "logs": logs}
