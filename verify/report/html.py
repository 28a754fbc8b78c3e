"""The report's pages: ``index.html`` (one sortable, filterable row per log with units in
the headers and a coloured badge per audit verdict; per scenario a comparison section;
the energy bars) and ``logs/<tag>.html`` per log (summary, the audits as tables of
criterion, measured, bound, unit and verdict with every violation linked to its row
``#iv-<k_i>`` of the per-interval table, the figures, thumbnails of the worst intervals).

Every link is relative (the folder works where it is copied); figures are plotly.js
``.js`` files loaded lazily by ``assets/report.js``, each with its static PNG linked.
"""

from __future__ import annotations

import html
import math
from collections.abc import Hashable, Mapping, Sequence
from pathlib import Path

from replay.types import Cell
from verify.analysis.compare import CompareRow
from verify.report.model import Comparison, LogAnalysis, ReportFigure

ASSETS = Path(__file__).resolve().parent / "assets"
#: violations linked per audit on a log page
MAX_LINKS = 100

#: audit -> (criterion, measured key, bound: a number or a key of the audit's numbers,
#: unit); "truth_" + key is shown too where the audit has the ground-truth figure
CRITERIA: dict[str, tuple[tuple[str, str, float | str, str], ...]] = {
    "lemma2": (("open-loop errors above the bound (12)", "violations", 0.0, "count"),
               ("largest measured / bound (12)", "max_ratio", 1.0, "ratio")),
    "assumption": (("one-step residuals above xi_bar (8)", "count_over", 0.0, "count"),
                   ("largest one-step residual (8)", "max_residual_px", "xi_bar_px", "px")),
    "theorem1": (("assumed xi_bar within the admissible (17) for every m",
                  "assumed_xi_bar_px", "admissible_min_px", "px"),),
    "condition19": (("(20) violated where (19) certified", "violations_20_certified", 0.0,
                     "count"),
                    ("(19) terms differing from the logged ones", "mismatches", 0.0, "count"),
                    ("certified flags differing from (19)", "certified_mismatches", 0.0,
                     "count")),
    "constraints": (("steps over the input bounds (6)", "input_violations", 0.0, "count"),
                    ("steps out of the image bounds (7)", "feature_violations", 0.0,
                     "count")),
    "void_guarantee": (("d > 1 granted with (9d) not met", "void_d_count", 0.0, "count"),
                       ("uncertified triggers", "uncertified_count", 0.0, "count")),
}

#: index columns: (key of the logs table, header with unit, how to show)
INDEX_COLUMNS = (("scenario", "scenario", "t"), ("policy", "policy", "t"),
                 ("plant", "plant", "t"), ("steps", "steps", "i"),
                 ("vta_calls", "VTA calls", "i"), ("reduction", "reduction [%]", "%"),
                 ("final_error_px_truth", "final error, truth [px]", "f"),
                 ("final_error_px_tracked", "final error, tracked [px]", "f"),
                 ("energy_total_j", "energy [J]", "f"))
#: per-log summary rows: key -> unit
SUMMARY_UNITS = {"steps": "steps", "vta_calls": "calls", "mpc_solves": "solves",
                 "failed_solves": "solves", "tracker_losses": "steps", "reduction": "%",
                 "transient_reduction": "%", "converged_reduction": "%", "enter_E_step": "step",
                 "final_error_px_truth": "px", "final_error_px_tracked": "px",
                 "uncertified": "triggers",
                 "lemma2_violations": "count", "lemma2_max_ratio": "ratio",
                 "assumption_violations": "count", "max_residual_px": "px",
                 "recommended_xi_bar_px": "px", "xi_bar_px": "px", "energy_total_j": "J"}
INTERVAL_COLUMNS = (("k_i", "k_i [step]"), ("t_s", "t [s]"), ("d_i", "d_i [steps]"),
                    ("certified", "certified (19)"), ("margin_at_d", "(19) margin at d"),
                    ("d_largest", "largest certified d [steps]"),
                    ("d_first", "d before first failure [steps]"),
                    ("terminal_met", "(9d) met"), ("cost", "J* [-]"),
                    ("lemma2_checked", "Lemma 2 points"),
                    ("lemma2_max_ratio", "Lemma 2 max ratio"))


def esc(x: Cell | None) -> str:
    return html.escape(str(x), quote=True)


def fmt(v: Cell | None, how: str = "f") -> str:
    """A cell's text: ``%`` a fraction as percent, ``i`` an integer, ``f`` 4 digits."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        x = float(v)
        if not math.isfinite(x):
            return "–"
        if how == "%":
            return f"{100 * x:.1f}"
        if how == "i" or (x.is_integer() and abs(x) < 1e12 and how != "f"):
            return f"{int(x)}"
        return f"{x:.4g}"
    return str(v)


def cell(v: Cell | None, how: str = "f", inner: str | None = None) -> str:
    """A ``<td>`` with the raw value in ``data-v`` (what the page sorts by)."""
    raw = "" if isinstance(v, float) and not math.isfinite(v) else v
    if isinstance(raw, bool):
        raw = int(raw)
    cls = ' class="t"' if how == "t" else ""
    return f'<td{cls} data-v="{esc(raw)}">{inner if inner is not None else esc(fmt(v, how))}</td>'


def badge(passed: bool | None, word: str | None = None) -> str:
    """A coloured verdict: green pass, red FAIL, grey n/a (or ``word``)."""
    cls = "na" if passed is None else ("pass" if passed else "fail")
    text = word or {"na": "n/a", "pass": "pass", "fail": "FAIL"}[cls]
    return f'<span class="badge {cls}">{esc(text)}</span>'


def page(title: str, body: str, assets: str) -> str:
    """A whole page; ``assets`` is the relative path of the assets folder (with '/')."""
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<meta name='viewport' content='width=device-width'><title>{esc(title)}</title>"
            f"<link rel='stylesheet' href='{assets}report.css'></head>"
            f"<body data-assets='{assets}'>{body}"
            f"<script src='{assets}report.js'></script></body></html>")


def figure_html(f: ReportFigure, out_dir: Path, up: str) -> str:
    """A lazily loaded figure; ``up`` is the page's path back to the report folder."""
    png = up + f.path.relative_to(out_dir).as_posix()
    if f.script is None:
        return f'<figure class="fig"><img src="{esc(png)}" alt="{esc(f.kind)}"></figure>'
    js = up + f.script.relative_to(out_dir).as_posix()
    return (f'<figure class="fig" data-fig="{esc(f.fig_id)}" data-src="{esc(js)}">'
            f'<div class="plot" style="height:{f.height or 380}px"></div>'
            f'<figcaption>{esc(f.kind)}: '
            f'<a href="{esc(png)}">static PNG</a></figcaption></figure>')


def table(head: Sequence[tuple[str, str]], rows: Sequence[str], tid: str = "",
          sortable: bool = True) -> str:
    """``head``: (header text, "t" for text columns else "") pairs; rows: ``<tr>`` HTML."""
    ths = "".join(f'<th class="{c}">{esc(h)}</th>' for h, c in head)
    attrs = (f' id="{tid}"' if tid else "") + (' class="sortable"' if sortable else "")
    return f"<table{attrs}><thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def filter_box(tid: str, hint: str) -> str:
    return (f'<div class="filter"><label>filter: <input type="search" data-filter="{tid}" '
            f'placeholder="{esc(hint)}"></label> <span id="{tid}-count"></span></div>')


# --- the index ----------------------------------------------------------------------

#: the policy comparison's columns: (header with unit, how to show)
COMPARE_HEAD = (("log", "t"), ("policy", "t"), ("VTA calls", ""), ("steps", ""),
                ("reduction [%]", ""), ("certified [%]", ""), ("failed audits", "t"),
                ("violations", "t"), ("final error [px]", ""), ("error source", "t"),
                ("in image (7)", "t"), ("energy [J]", ""), ("VTA / MPC / loco [J]", "t"))


def _compare_row(r: CompareRow, tag: str) -> str:
    img = {True: "yes", False: "no", None: "n/a"}[r.in_image_every_step]
    split = f"{r.energy_vta_j:.1f} / {r.energy_mpc_j:.1f} / {r.energy_locomotion_j:.0f}"
    cells = [cell(tag, "t", f'<a href="logs/{esc(tag)}.html">{esc(tag)}</a>'),
             cell(r.policy, "t"), cell(r.vta_calls, "i"), cell(r.steps, "i"),
             cell(r.reduction, "%"), cell(r.certified_share, "%"),
             cell(r.failed_audits, "t", badge(True, "none") if not r.failed_audits
                  else badge(False, r.failed_audits)),
             cell(r.violations or "-", "t"), cell(r.final_error_px),
             cell(r.final_error_source, "t"), cell(img, "t"), cell(r.energy_j),
             cell(split, "t")]
    return f"<tr>{''.join(cells)}</tr>"


def compare_section(c: Comparison, tags: Mapping[str, str]) -> str:
    """The scenario's policy comparison (``stibvs-verify compare`` on its logs): the
    table and the figure (VTA calls against final error, marker = audit verdict)."""
    base = c.out_dir.parent.parent
    folder = c.out_dir.relative_to(base).as_posix()
    tid = f"cmp-{''.join(ch if ch.isalnum() else '-' for ch in c.scenario)}"
    rows = [_compare_row(r, tags.get(r.log, Path(r.log).stem)) for r in c.rows]
    files = ", ".join(f"<a href='{esc(folder)}/compare.{x}'>compare.{x}</a>"
                      for x in ("csv", "md", "json"))
    return (f"<h3>Policy comparison</h3><p class='note'>As <code>stibvs-verify compare"
            f"</code> writes it ({files}): reduction against the scenario's periodic run, "
            "energy on the comparison's platform. Figure: filled marker, every audit "
            "passed; cross, an audit failed.</p>"
            f"<div class='scroll'>{table(COMPARE_HEAD, rows, tid)}</div>"
            f"<figure class='fig compare'><img src='{esc(folder)}/compare.png' "
            f"alt='VTA calls against final error, {esc(c.scenario)}'></figure>")



def _index_row(tag: str, row: Mapping[Hashable, Cell | None], verdicts: Mapping[str, bool],
               audits: Sequence[str]) -> str:
    cells = [cell(tag, "t", f'<a href="logs/{esc(tag)}.html">{esc(tag)}</a>')]
    cells += [cell(row.get(k, ""), how) for k, _, how in INDEX_COLUMNS[:-1]]
    for name in audits:
        v = verdicts.get(name)
        cells.append(cell("" if v is None else ("pass" if v else "FAIL"), "t", badge(v)))
    cells.append(cell(row.get("energy_total_j", math.nan)))
    return f"<tr id=\"log-{esc(tag)}\">{''.join(cells)}</tr>"


def write_index(out_dir: Path, analyses: Sequence[LogAnalysis], tags: Sequence[str],
                logs_rows: Sequence[Mapping[Hashable, Cell | None]], figs: Sequence[ReportFigure],
                counts: Mapping[str, int],
                compared: Mapping[str, Comparison] | None = None) -> Path:
    """``index.html``: the logs table, the comparison sections (Fig. 4-6 of the
    scenario's logs and, with several policies, their policy comparison), the energy
    bars."""
    head = [("log", "t")] + [(h, how if how == "t" else "") for _, h, how in INDEX_COLUMNS[:-1]]
    audits = list(dict.fromkeys(n for a in analyses for n in a.audits))  # as run, in order
    head += [(n, "t") for n in audits] + [("energy [J]", "")]
    rows = [_index_row(t, r, {k: bool(d["passed"]) for k, d in a.audits.items()}, audits)
            for t, r, a in zip(tags, logs_rows, analyses, strict=True)]
    fails = sum(1 for a in analyses if not all(d["passed"] for d in a.audits.values()))
    parts = [f"<h1>stibvs verification report</h1><p>{len(analyses)} log(s), {fails} with "
             "a failed audit. Machine-readable: <a href='report.json'>report.json</a>, "
             "<a href='logs.csv'>logs.csv</a> / logs.parquet, <a href='intervals.csv'>"
             "intervals.csv</a> / intervals.parquet, <a href='audits.csv'>audits.csv</a>. "
             "Click a header to sort; type to filter (e.g. <code>FAIL self</code>).</p>",
             "<h2>Logs</h2>", filter_box("logs", "words that must appear in the row"),
             f"<div class='scroll'>{table(head, rows, 'logs')}</div>"]
    by_path = {a.path: t for a, t in zip(analyses, tags, strict=True)}
    for name, n in counts.items():
        sec = [f for f in figs if f.kind.startswith(f"compare:{name}:")]
        if not sec:
            continue
        labels = sec[0].data.get("labels", [])
        shown = labels if isinstance(labels, list) else []
        cmp = (compared or {}).get(name)
        parts.append(f"<h2 id='scenario-{esc(name)}'>Scenario {esc(name)}: comparison</h2>"
                     + (compare_section(cmp, by_path) if cmp is not None else "")
                     + f"<p class='note'>{len(shown)} of {n} logs drawn, one per policy first."
                     "</p>" + "".join(figure_html(f, out_dir, "") for f in sec))
    energy = [f for f in figs if f.kind == "energy"]
    parts.append("<h2>Energy per component</h2>"
                 + "".join(figure_html(f, out_dir, "") for f in energy))
    path = out_dir / "index.html"
    path.write_text(page("stibvs report", "".join(parts), "assets/"), encoding="utf-8")
    return path
