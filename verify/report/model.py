"""The report's data types: what a worker returns of one log (:class:`LogAnalysis`), the
figures, the policy comparisons and the written report. Plain data, so that a worker's
result pickles and the report's modules (figures, pages, index, cache) all read the same
types from here."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TypedDict

import pandas as pd

from replay.types import F64, Row
from verify.analysis.compare import CompareRow
from verify.report.plots import FigData


@dataclass(frozen=True)
class ReportFigure:
    """A figure of the report: the log's tag (``""`` for a cross-log figure), what it
    shows, its PNG, its interactive ``.js`` (``script``) and the data drawn."""

    log: str
    kind: str
    path: Path
    data: FigData = field(default_factory=dict)
    script: Path | None = None
    height: int = 0  # of the interactive figure [CSS px]

    @property
    def fig_id(self) -> str:
        return self.path.stem

    def moved(self, root: Path) -> ReportFigure:
        """The same figure with its paths under ``root``."""
        script = None if self.script is None else root / self.script
        return ReportFigure(self.log, self.kind, root / self.path, self.data, script,
                            self.height)


class AuditSummary(TypedDict):
    """An :class:`AuditResult` as plain data, its rows counted (``rows``), not kept."""

    name: str
    passed: bool
    verdict: str
    summary: str
    numbers: dict[str, float]
    steps: list[int]
    rows: int
    source: str


class LogArrays(TypedDict):
    """The per-step data of one log for its figures (see :class:`LogAnalysis`)."""

    features: F64  # (steps, 2n) [px] of feature_source
    errors: F64  # features - s* [px]
    feature_source: str  # "tracked" or "ground truth"
    flags: F64  # (steps,) 1.0 at a trigger
    truth_features: F64 | None  # (steps, 2n) [px] when another source than features
    residuals: dict[str, F64]  # source -> one-step residual norms [px]
    has_frames: bool  # the log's frames were tracked (thumbnails possible)


class LogScene(TypedDict):
    """What the figures need of the scenario (see :class:`LogAnalysis`)."""

    dt: float  # [s]
    goal: list[float]  # s* [px]
    u_bounds: list[float]  # [px]
    v_bounds: list[float]  # [px]
    xi_bar: float  # [px]
    size: tuple[int, int]  # the camera's (width, height) [px]


@dataclass
class LogAnalysis:
    """Everything the report needs of one log, as plain data.

    ``summary``: the logs-table row (counts, reduction, final error [px], violations,
    recommended xi_bar [px], energy [J]); ``audits``: name -> AuditResult fields (rows
    left out); ``intervals``: one row per trigger interval; ``arrays``: per-step data for
    the figures (features and errors [px] of ``feature_source``, the true features [px] when
    they are another source, trigger flags, residuals [px]); ``lemma2_rows``:
    the Lemma 2 audit rows of the figure's source; ``scene``: dt [s], goal and image
    bounds [px], xi_bar [px]; ``energy``: breakdown [J] by component."""

    path: str
    scenario: str
    policy: str
    worker: str
    summary: Row
    audits: dict[str, AuditSummary]
    intervals: list[Row]
    arrays: LogArrays
    lemma2_rows: list[Row]
    scene: LogScene
    energy: dict[str, float]
    notes: list[str] = field(default_factory=list)
    audit_ms_total: float = 0.0  # time spent on the audit tracking [ms] (not tabulated)
    files: dict[str, bytes] = field(default_factory=dict)  # report path -> content
    figures: list[ReportFigure] = field(default_factory=list)  # paths relative
    thumbs: dict[int, str] = field(default_factory=dict)  # k_i -> thumbnail path
    thumb_size: tuple[int, int] = (0, 0)  # of every thumbnail (width, height) [px]
    compare: CompareRow | None = None  # its row of `stibvs-verify compare`


@dataclass(frozen=True)
class Comparison:
    """The ``stibvs-verify compare`` output of one scenario's logs: its rows (reductions
    against the scenario's periodic run) and folder (``compare.{csv,md,json,png}``)."""

    scenario: str
    rows: list[CompareRow]
    out_dir: Path

    @property
    def png(self) -> Path:
        return self.out_dir / "compare.png"


@dataclass
class ReportResult:
    """A written report: its directory and page, the tables (name -> DataFrame), the
    figures, ``workers`` (addresses the per-log tasks ran on now), ``cluster_workers``
    (the scheduler's workers for Dask, else the same as ``workers``), the per-log
    analyses and their tags (the ``log`` column of the tables), how many logs came from
    the cache, and the policy comparison of each scenario with several policies."""

    out_dir: Path
    html: Path
    tables: dict[str, pd.DataFrame]
    figures: list[ReportFigure]
    workers: set[str]
    cluster_workers: set[str]
    analyses: list[LogAnalysis]
    tags: list[str]
    scheduler: str
    files: dict[str, list[Path]] = field(default_factory=dict)
    pages: dict[str, Path] = field(default_factory=dict)  # tag -> its page
    cached: int = 0  # logs taken from the report folder's cache (verify.report.cache)
    compared: dict[str, Comparison] = field(default_factory=dict)  # scenario -> comparison
