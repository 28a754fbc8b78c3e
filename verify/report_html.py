"""The report's figures and its page: per-log figures (Fig. 4, 5, 6, Lemma 2, residuals),
comparison figures for logs of one scenario under different policies, the energy bars,
and ``index.html`` (self-contained: figures by relative path, tables via
``DataFrame.to_html``)."""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from verify import plots
from verify.coverage import fmt

if TYPE_CHECKING:
    from verify.report import LogAnalysis

KINDS = ("feature_errors", "image_trajectories", "trigger_instants", "lemma2", "residuals")


@dataclass(frozen=True)
class ReportFigure:
    """A figure of the report: the log's tag (``""`` for a cross-log figure), what it
    shows, its PNG and the data drawn."""

    log: str
    kind: str
    path: Path
    data: dict[str, Any] = field(default_factory=dict)


def log_figures(a: LogAnalysis, tag: str, fig_dir: Path) -> list[ReportFigure]:
    """The per-log figures of one analysis; Fig. 4 and 5 draw the audit tracking and,
    in another colour, the ground truth when the log has it."""
    sc, ar = a.scene, a.arrays
    feats = {f"{a.policy} ({ar['feature_source']})": ar["features"]}
    if ar.get("truth_features") is not None:
        feats[f"{a.policy} (ground truth)"] = ar["truth_features"]
    goal = np.asarray(sc["goal"], dtype=float)
    made = [
        ("feature_errors", plots.fig_feature_errors(
            fig_dir / f"{tag}_feature_errors.png", {k: v - goal for k, v in feats.items()},
            sc["dt"], title=f"Fig. 4: s - s* [px], {tag}")),
        ("image_trajectories", plots.fig_image_trajectories(
            fig_dir / f"{tag}_image_trajectories.png", feats, sc["goal"],
            sc["u_bounds"], sc["v_bounds"], title=f"Fig. 5: image plane, {tag}")),
        ("trigger_instants", plots.fig_trigger_instants(
            fig_dir / f"{tag}_trigger_instants.png", {a.policy: ar["flags"]}, sc["dt"],
            title=f"Fig. 6: trigger instants, {tag}")),
        ("lemma2", plots.fig_lemma2(fig_dir / f"{tag}_lemma2.png", a.lemma2_rows,
                                    title=f"Lemma 2 (12), {tag}")),
        ("residuals", plots.fig_residuals(fig_dir / f"{tag}_residuals.png", ar["residuals"],
                                          sc["xi_bar"], sc["dt"],
                                          title=f"(8): residuals vs xi_bar, {tag}")),
    ]
    return [ReportFigure(tag, k, f.path, f.data) for k, f in made]


def _groups(analyses: Sequence[LogAnalysis], tags: Sequence[str]
            ) -> dict[str, list[tuple[str, LogAnalysis]]]:
    """Logs by scenario name, kept where the scenario ran under >= 2 policies."""
    by: dict[str, list[tuple[str, LogAnalysis]]] = {}
    for t, a in zip(tags, analyses, strict=True):
        by.setdefault(a.scenario, []).append((t, a))
    return {k: v for k, v in by.items() if len({a.policy for _, a in v}) > 1}


def comparison_figures(analyses: Sequence[LogAnalysis], tags: Sequence[str],
                       fig_dir: Path) -> list[ReportFigure]:
    """Side-by-side Fig. 4, 5 and 6 for each scenario run under several policies (one
    colour per log), and the energy bars of all logs."""
    out: list[ReportFigure] = []
    for name, items in _groups(analyses, tags).items():
        lab = {t: f"{a.policy} [{t}]" for t, a in items}
        sc = items[0][1].scene
        stem = fig_dir / f"compare_{_safe(name)}"
        made = [
            ("feature_errors", plots.fig_feature_errors(
                Path(f"{stem}_feature_errors.png"),
                {lab[t]: a.arrays["errors"] for t, a in items}, sc["dt"],
                title=f"Fig. 4: s - s* [px], {name}")),
            ("image_trajectories", plots.fig_image_trajectories(
                Path(f"{stem}_image_trajectories.png"),
                {lab[t]: a.arrays["features"] for t, a in items}, sc["goal"],
                sc["u_bounds"], sc["v_bounds"], title=f"Fig. 5: image plane, {name}")),
            ("trigger_instants", plots.fig_trigger_instants(
                Path(f"{stem}_trigger_instants.png"),
                {lab[t]: a.arrays["flags"] for t, a in items}, sc["dt"],
                title=f"Fig. 6: trigger instants, {name}")),
        ]
        out.extend(ReportFigure("", f"compare:{name}:{k}", f.path, f.data) for k, f in made)
    en = plots.fig_energy(fig_dir / "energy.png",
                          {t: a.energy for t, a in zip(tags, analyses, strict=True)},
                          title="energy breakdown [J]")
    out.append(ReportFigure("", "energy", en.path, en.data))
    return out


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "scenario"


# --- the page -------------------------------------------------------------------------

NA = "n/a"  # a figure the run does not have (never entered E, no truth, ...)
CSS = ("body{font-family:sans-serif;margin:1.5em;max-width:1200px}"
       "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
       "padding:2px 6px}.pass{color:#070}.fail{color:#b00}img{max-width:100%}"
       "section{border-top:2px solid #888;margin-top:2em}")


def _img(fig: ReportFigure, out_dir: Path) -> str:
    rel = fig.path.relative_to(out_dir).as_posix()
    return f'<figure><img src="{html.escape(rel)}" alt="{html.escape(fig.kind)}"></figure>'


def _audit_list(a: LogAnalysis) -> str:
    items = []
    for d in a.audits.values():
        cls, word = ("pass", "PASS") if d["passed"] else ("fail", "FAIL")
        nums = ", ".join(f"{k} = {fmt(v, '.4g')}" for k, v in d["numbers"].items())
        items.append(f'<li><b class="{cls}">{word}</b> <b>{html.escape(d["name"])}</b>: '
                     f'{html.escape(d["summary"])}<br><small>{html.escape(nums)}</small></li>')
    return "<ul>" + "".join(items) + "</ul>"


def _log_section(a: LogAnalysis, tag: str, tables: dict[str, pd.DataFrame],
                 figs: Sequence[ReportFigure], out_dir: Path) -> str:
    row = tables["logs"][tables["logs"]["log"] == tag].T
    iv = tables["intervals"]
    iv = iv[iv["log"] == tag].drop(columns=["log", "scenario", "policy"])
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in a.notes)
    return (f'<section id="{html.escape(tag)}"><h2>{html.escape(tag)}: '
            f'{html.escape(a.scenario)} / {html.escape(a.policy)}</h2>'
            f"<p>{html.escape(a.path)}</p><h3>Summary</h3>"
            f"{row.to_html(header=False, float_format=lambda x: f'{x:.4g}', na_rep=NA)}"
            f"<ul>{notes}</ul><h3>Audits</h3>{_audit_list(a)}"
            f"<h3>Figures</h3>{''.join(_img(f, out_dir) for f in figs if f.log == tag)}"
            f"<details><summary>Trigger intervals ({len(iv)})</summary>"
            f"{iv.to_html(index=False, float_format=lambda x: f'{x:.4g}', na_rep=NA)}"
            "</details>"
            "</section>")


def write_html(out_dir: Path, analyses: Sequence[LogAnalysis], tags: Sequence[str],
               tables: dict[str, pd.DataFrame], figs: Sequence[ReportFigure]) -> Path:
    """Write ``out_dir/index.html`` and return its path."""
    cross = "".join(_img(f, out_dir) for f in figs if not f.log)
    cols = [c for c in ("log", "scenario", "policy", "steps", "vta_calls", "mpc_solves",
                        "reduction", "final_error_px_truth", "uncertified", "lemma2_violations",
                        "assumption_violations", "recommended_xi_bar_px", "energy_total_j",
                        "audits_passed") if c in tables["logs"].columns]
    overview = tables["logs"][cols].to_html(index=False, float_format=lambda x: f"{x:.4g}",
                                            na_rep=NA)
    body = "".join(_log_section(a, t, tables, figs, out_dir)
                   for a, t in zip(analyses, tags, strict=True))
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>stibvs report"
            f"</title><style>{CSS}</style></head><body><h1>stibvs verification report</h1>"
            f"<p>{len(analyses)} log(s). Tables: logs.csv/.parquet, intervals.csv/.parquet, "
            f"audits.csv.</p>{overview}<h2>Comparisons</h2>{cross}{body}</body></html>")
    path = out_dir / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
