"""The batch report: many logs audited in parallel, written as tables, figures and pages.

The modules import one way (a layers contract in ``pyproject.toml``): the static plots
(:mod:`~verify.report.plots`) <- the data types (:mod:`~verify.report.model`) <- the
interactive figures and the thumbnails (:mod:`~verify.report.interactive`,
:mod:`~verify.report.thumbs`) <- the report's figures and the per-log cache
(:mod:`~verify.report.figs`, :mod:`~verify.report.cache`) <- the index
(:mod:`~verify.report.html`) <- the per-log pages (:mod:`~verify.report.page`) <- the
orchestrator (:mod:`~verify.report.build`)."""

from verify.report.build import build_report
from verify.report.model import LogAnalysis, ReportResult

__all__ = ["LogAnalysis", "ReportResult", "build_report"]
