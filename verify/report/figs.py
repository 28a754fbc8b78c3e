"""The report's figures, each twice: a static PNG (:mod:`verify.report.plots`, for the README
and the Markdown summary) and an interactive plotly.js figure (:mod:`verify.report.interactive`,
a ``.js`` file the page loads lazily). Per-log figures (Fig. 4, 5, 6, Lemma 2,
residuals) and the frame thumbnails are made by :func:`render_log` in the worker that
analysed the log, returned as file contents; the comparison figures (one scenario,
several logs) and the energy bars by :func:`comparison_figures`, their PNGs drawn by the
local workers when the report has them (the parent meanwhile writes the tables).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from verify.report import interactive, plots
from verify.report.model import LogAnalysis, ReportFigure
from verify.report.thumbs import thumbnails, worst_intervals

#: a pool's ``submit``: ``fn(*args, **kw)`` run elsewhere, its result a future
Submit = Callable[..., Future[Any]]

KINDS = ("feature_errors", "image_trajectories", "trigger_instants", "lemma2", "residuals")
#: logs drawn in one comparison figure (distinct policies first)
MAX_COMPARED = 12


def _pair(fig_dir: Path, log: str, kind: str, stem: str, png: plots.Figure,
          spec: interactive.Spec) -> ReportFigure:
    js = fig_dir / f"{stem}.js"
    js.write_text(interactive.figure_script(png.path.stem, spec), encoding="utf-8")
    height = spec["layout"]["height"]  # an int: _layout's default or an int given to it
    return ReportFigure(log, kind, png.path, png.data, js,
                        height if isinstance(height, int) else 0)


def log_figures(a: LogAnalysis, tag: str, fig_dir: Path) -> list[ReportFigure]:
    """The per-log figures of one analysis, PNG and ``.js``; Fig. 4 and 5 draw the
    audit tracking and, in another colour, the ground truth when the log has it."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    sc, ar = a.scene, a.arrays
    feats = {f"{a.policy} ({ar['feature_source']})": ar["features"]}
    truth = ar.get("truth_features")
    if truth is not None:
        feats[f"{a.policy} (ground truth)"] = truth
    goal = np.asarray(sc["goal"], dtype=float)
    errs = {k: v - goal for k, v in feats.items()}
    flags = {a.policy: ar["flags"]}
    titles = {"feature_errors": f"Fig. 4: s - s* [px], {tag}",
              "image_trajectories": f"Fig. 5: image plane [px], {tag}",
              "trigger_instants": f"Fig. 6: trigger intervals d, {tag}",
              "lemma2": f"Lemma 2 (12): open-loop error vs bound [px], {tag}",
              "residuals": f"(8): one-step residuals vs xi_bar [px], {tag}"}
    out = []
    for kind in KINDS:
        stem, title = f"{tag}_{kind}", titles[kind]
        png_path = fig_dir / f"{stem}.png"
        if kind == "feature_errors":
            png = plots.fig_feature_errors(png_path, errs, sc["dt"], title=title)
            spec = interactive.feature_errors(errs, sc["dt"], title)
        elif kind == "image_trajectories":
            png = plots.fig_image_trajectories(png_path, feats, sc["goal"], sc["u_bounds"],
                                               sc["v_bounds"], title=title)
            spec = interactive.image_trajectories(feats, sc["goal"], sc["u_bounds"],
                                                  sc["v_bounds"], title)
        elif kind == "trigger_instants":
            png = plots.fig_trigger_instants(png_path, flags, sc["dt"], title=title)
            spec = interactive.trigger(flags, sc["dt"], title)
        elif kind == "lemma2":
            png = plots.fig_lemma2(png_path, a.lemma2_rows, title=title)
            spec = interactive.lemma2(a.lemma2_rows, title)
        else:
            png = plots.fig_residuals(png_path, ar["residuals"], sc["xi_bar"], sc["dt"],
                                      title=title)
            spec = interactive.residuals(ar["residuals"], sc["xi_bar"], sc["dt"], title)
        out.append(_pair(fig_dir, tag, kind, stem, png, spec))
    return out


def render_log(a: LogAnalysis, tag: str,
               frames: Mapping[int, NDArray[np.uint8]] | None = None) -> None:
    """Make the per-log figures and the thumbnails of the worst intervals (at most
    :data:`verify.report.thumbs.MAX_THUMBS`) in a temporary folder; keep them in ``a.files``
    (path relative to the report folder -> bytes), ``a.figures`` (relative paths) and
    ``a.thumbs`` (k_i -> relative path), drawn on ``frames`` (step -> frame shrunk to
    the thumbnail width, :func:`verify.load.load_history`). Runs where the log was
    analysed."""
    with tempfile.TemporaryDirectory(prefix="stibvs-report-") as tmp:
        root = Path(tmp)
        figs = log_figures(a, tag, root / "figures")
        for f in figs:
            for p in (f.path, f.script):
                if p is not None:
                    a.files[p.relative_to(root).as_posix()] = p.read_bytes()
        a.figures = [ReportFigure(f.log, f.kind, f.path.relative_to(root), f.data,
                                  None if f.script is None else f.script.relative_to(root),
                                  f.height) for f in figs]
    picks = worst_intervals(a.intervals, a.lemma2_rows)
    if picks and frames and a.arrays.get("has_frames"):
        truth = a.arrays.get("truth_features")
        if truth is None and a.arrays["feature_source"] == "ground truth":
            truth = a.arrays["features"]
        made = thumbnails(frames, a.scene["size"], picks, a.arrays["features"], truth,
                          a.scene["goal"])
        for k_i, (png, size) in made.items():
            rel = f"thumbs/{tag}_{k_i:05d}.png"
            a.files[rel] = png
            a.thumbs[k_i] = rel
            a.thumb_size = size


def _groups(analyses: Sequence[LogAnalysis], tags: Sequence[str]
            ) -> dict[str, list[tuple[str, LogAnalysis]]]:
    """Logs by scenario name, kept where the scenario has >= 2 logs; at most
    :data:`MAX_COMPARED` per scenario, one per policy first."""
    by: dict[str, list[tuple[str, LogAnalysis]]] = {}
    for t, a in zip(tags, analyses, strict=True):
        by.setdefault(a.scenario, []).append((t, a))
    out = {}
    for name, items in by.items():
        if len(items) < 2:
            continue
        one: dict[str, tuple[str, LogAnalysis]] = {}
        for it in items:
            one.setdefault(it[1].policy, it)
        first = list(one.values())
        rest = [it for it in items if it not in first]
        out[name] = (first + rest)[:MAX_COMPARED]
    return out


def scenario_counts(analyses: Sequence[LogAnalysis]) -> dict[str, int]:
    """Logs per scenario name."""
    out: dict[str, int] = {}
    for a in analyses:
        out[a.scenario] = out.get(a.scenario, 0) + 1
    return out


def _now(fn: Callable[..., plots.Figure], *args: Any, **kw: Any) -> Future[plots.Figure]:
    """``fn(*args, **kw)`` as a finished future (the drawing without a pool)."""
    fut: Future[plots.Figure] = Future()
    fut.set_result(fn(*args, **kw))
    return fut


def comparison_figures(analyses: Sequence[LogAnalysis], tags: Sequence[str],
                       fig_dir: Path, submit: Submit | None = None
                       ) -> Callable[[], list[ReportFigure]]:
    """Fig. 4, 5 and 6 for each scenario with several logs (one colour per log), and the
    energy bars of all logs; PNG and ``.js``. The PNGs are drawn by ``submit`` (a process
    pool's, which draws them beside the caller), else here; the call returned gives the
    figures once drawn."""
    fig_dir.mkdir(parents=True, exist_ok=True)
    run = submit or _now
    todo: list[tuple[str, str, Future[plots.Figure], interactive.Spec]] = []
    for name, items in _groups(analyses, tags).items():
        lab = {t: f"{a.policy} [{t}]" for t, a in items}
        sc = items[0][1].scene
        stem = f"compare_{safe_name(name)}"
        errs = {lab[t]: a.arrays["errors"] for t, a in items}
        feats = {lab[t]: a.arrays["features"] for t, a in items}
        flags = {lab[t]: a.arrays["flags"] for t, a in items}
        t4, t5, t6 = (f"Fig. 4: s - s* [px], {name}", f"Fig. 5: image plane [px], {name}",
                      f"Fig. 6: trigger intervals d, {name}")
        todo += [
            (f"compare:{name}:feature_errors", f"{stem}_feature_errors", run(
                plots.fig_feature_errors, fig_dir / f"{stem}_feature_errors.png", errs,
                sc["dt"], title=t4), interactive.feature_errors(errs, sc["dt"], t4)),
            (f"compare:{name}:image_trajectories", f"{stem}_image_trajectories", run(
                plots.fig_image_trajectories, fig_dir / f"{stem}_image_trajectories.png",
                feats, sc["goal"], sc["u_bounds"], sc["v_bounds"], title=t5),
             interactive.image_trajectories(feats, sc["goal"], sc["u_bounds"],
                                            sc["v_bounds"], t5)),
            (f"compare:{name}:trigger_instants", f"{stem}_trigger_instants", run(
                plots.fig_trigger_instants, fig_dir / f"{stem}_trigger_instants.png", flags,
                sc["dt"], title=t6), interactive.trigger(flags, sc["dt"], t6)),
        ]
    bars = {t: a.energy for t, a in zip(tags, analyses, strict=True)}
    todo.append(("energy", "energy", run(plots.fig_energy, fig_dir / "energy.png", bars,
                                         title="energy breakdown [J]"),
                 interactive.energy(bars, "energy breakdown [J]")))
    return lambda: [_pair(fig_dir, "", kind, stem, fut.result(), spec)
                    for kind, stem, fut, spec in todo]


def safe_name(name: str) -> str:
    """``name`` as a file name (letters, digits, ``-`` and ``_``)."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "scenario"
