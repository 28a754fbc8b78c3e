"""One report page per log, ``logs/<tag>.html``: summary (with units), the audits as
tables (criterion, measured, bound, unit, verdict), every violated step linked to its
trigger interval's row ``#iv-<k_i>`` of the per-interval table, the figures (lazily
loaded), and thumbnails of the logged frame for the worst intervals."""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from verify.report.html import (
    CRITERIA,
    INTERVAL_COLUMNS,
    MAX_LINKS,
    SUMMARY_UNITS,
    badge,
    cell,
    esc,
    figure_html,
    filter_box,
    fmt,
    page,
    table,
)
from verify.report.model import AuditSummary, LogAnalysis, ReportFigure

Criterion = tuple[str, float, float, str, bool | None]


def unit_of(key: str) -> str:
    """The unit of an audit figure from its name's suffix (``_px`` -> px, ...)."""
    for suffix, unit in (("_px", "px"), ("_j", "J"), ("_ms", "ms"), ("_s", "s"),
                         ("_step", "step"), ("steps", "steps"), ("reduction", "fraction"),
                         ("_frac", "fraction"), ("ratio", "ratio"), ("over_min", "ratio")):
        if key.endswith(suffix):
            return unit
    counted = ("violations", "count", "triggers", "checked", "mismatches", "violated")
    return "count" if any(w in key for w in counted) else "–"


def criteria(audit: AuditSummary) -> list[Criterion]:
    """(criterion, measured, bound, unit, held) rows of one audit (``held`` None when
    the measured figure is not finite); the ground-truth variant where there is one."""
    nums: Mapping[str, float] = audit["numbers"]
    out: list[Criterion] = []
    for label, key, bound, unit in CRITERIA.get(audit["name"], ()):
        b = float(nums.get(bound, math.nan)) if isinstance(bound, str) else float(bound)
        for prefix, suffix in (("", ""), ("truth_", " (ground truth)")):
            if prefix + key not in nums:
                continue
            m = float(nums[prefix + key])
            held = None if not (math.isfinite(m) and math.isfinite(b)) else m <= b
            out.append((label + suffix, m, b, unit, held))
    return out


def _audit_table(audit: AuditSummary, anchors: Sequence[int]) -> str:
    rows = [f"<tr>{cell(c, 't')}{cell(m)}{cell(b)}{cell(u, 't')}"
            f"{cell('' if h is None else h, 't', badge(h, 'held' if h else None))}</tr>"
            for c, m, b, u, h in criteria(audit)]
    listed = {k for _, k, _, _ in CRITERIA.get(audit["name"], ())}
    listed |= {"truth_" + k for k in listed} | {
        b for _, _, b, _ in CRITERIA.get(audit["name"], ()) if isinstance(b, str)}
    other = [f"<tr>{cell(k, 't')}{cell(v)}{cell('–', 't')}{cell(unit_of(k), 't')}"
             f"{cell('info', 't', badge(None, 'info'))}</tr>"
             for k, v in audit["numbers"].items() if k not in listed]
    head = [("criterion", "t"), ("measured", ""), ("bound", ""), ("unit", "t"),
            ("verdict", "t")]
    steps = list(audit["steps"])
    links = "".join(f'<a href="#iv-{k_i}" class="viol" data-step="{k}">step {k}</a>'
                    for k in steps[:MAX_LINKS] for k_i in [interval_of(k, anchors)]
                    if k_i is not None)
    more = f" and {len(steps) - MAX_LINKS} more" if len(steps) > MAX_LINKS else ""
    viol = (f"<p class='viol'>Violations ({len(steps)}), each linked to its trigger "
            f"interval: {links}{more}</p>") if steps else ""
    name = audit["name"]
    return (f"<h3 id='audit-{esc(name)}'>{badge(bool(audit['passed']))} {esc(name)}</h3>"
            f"<p class='note'>{esc(audit['summary'])} (source: {esc(audit['source'])})</p>"
            f"{table(head, rows + other, sortable=False)}{viol}")


def interval_of(step: int, k_list: Sequence[int]) -> int | None:
    """The trigger ``k_i`` of the interval holding ``step`` (``k_list`` sorted)."""
    i = bisect.bisect_right(k_list, step) - 1
    return k_list[i] if i >= 0 else None


def _intervals(a: LogAnalysis, dt: float) -> str:
    head = [(h, "") for _, h in INTERVAL_COLUMNS] + [("frame", "t")]
    w, h = a.thumb_size
    size = f'width="{w // 2}" height="{h // 2}"'  # the space reserved before it loads
    rows = []
    for r in a.intervals:
        k_i = int(r["k_i"])
        vals = {**r, "t_s": k_i * dt}
        cells = "".join(cell(vals[k], "f" if k in ("t_s", "margin_at_d", "cost",
                                                   "lemma2_max_ratio") else "i")
                        for k, _ in INTERVAL_COLUMNS)
        th = a.thumbs.get(k_i)
        img = (f'<a href="../{esc(th)}"><img class="thumb" loading="lazy" {size} '
               f'src="../{esc(th)}" alt="frame of interval {k_i}"></a>') if th else ""
        rows.append(f'<tr id="iv-{k_i}">{cells}{cell("yes" if th else "", "t", img)}</tr>')
    return filter_box("intervals", "e.g. a step number") + table(head, rows, "intervals")


def _thumbs(a: LogAnalysis) -> str:
    if not a.thumbs:
        return "<p class='note'>No frames in this log: no thumbnails.</p>"
    ratio = {int(r["k_i"]): r["lemma2_max_ratio"] for r in a.intervals}
    w, h = a.thumb_size
    items = "".join(
        f'<figure><a href="#iv-{k_i}"><img class="thumb" loading="lazy" src="../{esc(p)}" '
        f'width="{w}" height="{h}" alt="interval {k_i}"></a>'
        f'k_i = {k_i}, ratio {fmt(ratio.get(k_i, math.nan))}'
        "</figure>" for k_i, p in a.thumbs.items())
    return ("<p class='note'>The frames of the intervals with the largest Lemma 2 ratio: "
            "audit-tracked features (green circles), true projection (red crosses), goal "
            f"s* (grey squares).</p><div class='thumbs'>{items}</div>")


def write_log_page(out_dir: Path, a: LogAnalysis, tag: str,
                   figs: Sequence[ReportFigure]) -> Path:
    """Write ``out_dir/logs/<tag>.html`` and return its path."""
    anchors = sorted(int(r["k_i"]) for r in a.intervals)
    summ = [f"<tr>{cell(k, 't')}{cell(v, '%' if k.endswith('reduction') else 'f')}"
            f"{cell(SUMMARY_UNITS.get(k, unit_of(k)), 't')}</tr>"
            for k, v in a.summary.items()]
    third = -(-len(summ) // 3)
    head = [("figure", "t"), ("value", ""), ("unit", "t")]
    summary = "".join(table(head, summ[i:i + third], sortable=False)
                      for i in range(0, len(summ), third))
    glance = " ".join(f"<a href='#audit-{esc(n)}'>{badge(bool(d['passed']), n)}</a>"
                      for n, d in a.audits.items())
    notes = "".join(f"<li>{esc(n)}</li>" for n in a.notes)
    body = (f"<p><a href='../index.html'>&larr; all logs</a></p>"
            f"<h1>{esc(tag)}: {esc(a.scenario)} / {esc(a.policy)}</h1>"
            f"<p class='note'>log: <span title='{esc(a.path)}'>{esc(Path(a.path).name)}</span>"
            f"</p><p>audits: {glance}</p><h2>Summary</h2>"
            f"<div class='cols'>{summary}</div>"
            f"<ul class='note'>{notes}</ul><h2>Audits</h2>"
            + "".join(_audit_table(d, anchors) for d in a.audits.values())
            + "<h2>Figures</h2>" + "".join(figure_html(f, out_dir, "../") for f in figs)
            + f"<h2>Worst intervals</h2>{_thumbs(a)}"
            + f"<h2>Trigger intervals ({len(a.intervals)})</h2>{_intervals(a, a.scene['dt'])}")
    path = out_dir / "logs" / f"{tag}.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page(f"stibvs report: {tag}", body, "../assets/"), encoding="utf-8")
    return path
