"""The report's figures: the paper's Fig. 4, 5, 6 and the audit figures.

Every function is a pure function of arrays (helpers extract them from an
:class:`~verify.history.AuditInput`), writes one PNG with the Agg backend and returns a
:class:`Figure`: the path and the data drawn, read back from the artists where that is
what a test checks (e.g. the trigger instants of Fig. 6). Several logs are passed as a
mapping ``label -> array`` and drawn in different colours (one colour per log).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeAlias

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure as MplFigure

from replay.types import F64, Cell
from verify.history import AuditInput

DPI = 80
COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
TINY = 1e-12  # floor for log-scale axes [px]

#: a value a figure drew: a count or figure, a label, an array, or lists and per-label
#: mappings of those (``d_hist``: d -> count)
FigValue: TypeAlias = (
    str | float | F64 | Sequence["FigValue"] | Mapping[str, "FigValue"] | Mapping[int, int])
FigData: TypeAlias = dict[str, FigValue]


@dataclass(frozen=True)
class Figure:
    """A written figure: its PNG and the data drawn (name -> value)."""

    path: Path
    data: FigData = field(default_factory=dict)


def colour(i: int) -> str:
    """The colour of the i-th log of a figure."""
    return COLOURS[i % len(COLOURS)]


#: fixed margins of each per-log figure (fractions of the figure): ``tight_layout`` draws
#: a figure once more to measure it, a third of the cost of a report's PNGs
MARGINS: dict[str, dict[str, float]] = {
    "feature_errors": {"left": 0.08, "right": 0.985, "bottom": 0.1, "top": 0.84,
                       "wspace": 0.32, "hspace": 0.32},
    "image_trajectories": {"left": 0.15, "right": 0.97, "bottom": 0.11, "top": 0.93},
    "trigger_instants": {"left": 0.06, "right": 0.99, "bottom": 0.15, "top": 0.86,
                         "wspace": 0.2},
    "lemma2": {"left": 0.08, "right": 0.99, "bottom": 0.14, "top": 0.87, "wspace": 0.25},
    "residuals": {"left": 0.1, "right": 0.98, "bottom": 0.15, "top": 0.9},
}


def _save(fig: MplFigure, out: Path, data: FigData, tight_box: bool = False,
          margins: str = "") -> Figure:
    """Write ``fig`` to ``out`` with the fixed :data:`MARGINS` of ``margins``, else laid
    out by ``tight_layout``; ``tight_box`` keeps artists outside the axes (a legend beside
    them) in the picture, at the cost of one more draw."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if margins:
        fig.subplots_adjust(**MARGINS[margins])
    else:
        fig.tight_layout()
    fig.savefig(out, dpi=DPI, bbox_inches="tight" if tight_box else None)
    plt.close(fig)
    return Figure(out, data)


# --- extracting the arrays from an AuditInput -----------------------------------------


def feature_track(inp: AuditInput) -> tuple[F64, str]:
    """Features ``(steps, 2n)`` [px] for the figures and their source: the audit
    tracking where it has any finite frame, else the ground truth."""
    if np.isfinite(inp.audit_features).any() or inp.truth_features is None:
        return inp.audit_features, "tracked"
    return inp.truth_features, "ground truth"


def feature_errors(inp: AuditInput) -> F64:
    """``s_k - s*`` ``(steps, 2n)`` [px] from :func:`feature_track`."""
    feats, _ = feature_track(inp)
    err: F64 = feats - np.asarray(inp.scenario.target.desired_features, dtype=float)
    return err


def trigger_flags(inp: AuditInput) -> F64:
    """1.0 at the steps with a VTA call (``record.track`` logged), 0.0 otherwise."""
    return np.array([1.0 if r.track is not None else 0.0 for r in inp.records])


# --- Fig. 4: feature errors -----------------------------------------------------------


def fig_feature_errors(out: Path, errors: Mapping[str, F64], dt: float,
                       title: str = "") -> Figure:
    """Fig. 4: the 2n coordinate errors ``s - s*`` [px] over time [s], one panel per
    coordinate (u1, v1, ..., u4, v4), one colour per log (``label -> (steps, 2n)``)."""
    n2 = next(iter(errors.values())).shape[1] if errors else 8
    fig, axes = plt.subplots(2, n2 // 2, figsize=(2.6 * n2 // 2, 4.4), sharex=True,
                             squeeze=False)
    names = [f"{'uv'[c % 2]}{c // 2 + 1}" for c in range(n2)]
    for i, (label, e) in enumerate(errors.items()):
        t = np.arange(e.shape[0]) * dt
        for c in range(n2):
            ax = axes[c % 2][c // 2]
            ax.plot(t, e[:, c], color=colour(i), lw=1.2, label=label if c == 0 else None)
    for c in range(n2):
        ax = axes[c % 2][c // 2]
        ax.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(f"{names[c]} - {names[c]}*", fontsize=9)
        if c % 2:
            ax.set_xlabel("t [s]")
        if c < 2:
            ax.set_ylabel("error [px]")
    if errors:
        fig.legend(loc="upper right", fontsize=8)
    fig.suptitle(title or "Fig. 4: feature errors s - s*", fontsize=10)
    data: FigData = {"labels": list(errors),
                     "errors": {k: np.asarray(v) for k, v in errors.items()},
                     "final_rms_px": {k: _final_rms(v) for k, v in errors.items()}}
    return _save(fig, out, data, margins="feature_errors")


def _final_rms(e: F64) -> float:
    ok = np.flatnonzero(np.all(np.isfinite(e), axis=1))
    return float(np.sqrt(np.mean(e[ok[-1]] ** 2))) if ok.size else float("nan")


# --- Fig. 5: image-plane trajectories -------------------------------------------------


def fig_image_trajectories(out: Path, features: Mapping[str, F64], goal: Sequence[float],
                           u_bounds: Sequence[float], v_bounds: Sequence[float],
                           title: str = "") -> Figure:
    """Fig. 5: each point's trajectory on the image plane [px] (paper frame, v down),
    the image border ``u_bounds`` x ``v_bounds`` [px], start (o) and goal s* (*)."""
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    u0, u1 = float(u_bounds[0]), float(u_bounds[1])
    v0, v1 = float(v_bounds[0]), float(v_bounds[1])
    ax.plot([u0, u1, u1, u0, u0], [v0, v0, v1, v1, v0], color="k", lw=1.0, label="border")
    g = np.asarray(goal, dtype=float)
    starts: dict[str, list[float]] = {}
    for i, (label, s) in enumerate(features.items()):
        ok = np.flatnonzero(np.all(np.isfinite(s), axis=1))
        for p in range(s.shape[1] // 2):
            ax.plot(s[:, 2 * p], s[:, 2 * p + 1], color=colour(i), lw=1.0,
                    label=label if p == 0 else None)
        if ok.size:
            starts[label] = [float(x) for x in s[ok[0]]]
            ax.plot(s[ok[0], 0::2], s[ok[0], 1::2], "o", color=colour(i), ms=5, mfc="none")
    ax.plot(g[0::2], g[1::2], "*", color="k", ms=9, label="goal s*")
    ax.set_xlim(u0 - 0.05 * (u1 - u0), u1 + 0.05 * (u1 - u0))
    ax.set_ylim(v1 + 0.05 * (v1 - v0), v0 - 0.05 * (v1 - v0))  # v grows downwards
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or "Fig. 5: feature trajectories on the image plane", fontsize=10)
    data: FigData = {"labels": list(features), "border": (u0, u1, v0, v1), "start": starts,
            "goal": [float(x) for x in g]}
    return _save(fig, out, data, margins="image_trajectories")


# --- Fig. 6: trigger instants ---------------------------------------------------------


def trigger_intervals(flags: F64) -> tuple[list[int], list[int]]:
    """The trigger steps ``k_i`` (flag 1) and their intervals ``d_i = k_{i+1} - k_i``
    (the last one runs to the end of the log) [steps]."""
    ks = [int(k) for k in np.flatnonzero(np.asarray(flags, dtype=float) == 1.0)]
    ds = [b - a for a, b in zip(ks, [*ks[1:], len(flags)], strict=True)]
    return ks, ds


def fig_trigger_instants(out: Path, flags: Mapping[str, F64], dt: float,
                         title: str = "") -> Figure:
    """Fig. 6, readable for any run length: the trigger interval ``d_i`` [steps] at each
    trigger instant over time [s] (one colour per log), and the histogram of d (log
    scale, counts on the bars).
    ``data["ones"][label]`` counts the trigger instants read back from the drawn points."""
    fig, (ax, hx) = plt.subplots(1, 2, figsize=(10.0, 3.4),
                                 gridspec_kw={"width_ratios": [2.4, 1.0]})
    ones: dict[str, int] = {}
    steps: dict[str, list[int]] = {}
    hists: dict[str, dict[int, int]] = {}
    n = max(len(flags), 1)
    width = 0.8 / n
    for i, (label, f) in enumerate(flags.items()):
        ks, ds = trigger_intervals(f)
        (line,) = ax.plot(np.asarray(ks, dtype=float) * dt, ds, "o-", color=colour(i), ms=3,
                          lw=0.8, drawstyle="steps-post", label=f"{label} ({len(ks)} triggers)")
        drawn = np.asarray(line.get_xdata(), dtype=float)
        ones[label] = int(drawn.size)
        steps[label] = ks
        vals, counts = np.unique(np.asarray(ds, dtype=int), return_counts=True)
        hists[label] = {int(v): int(c) for v, c in zip(vals, counts, strict=True)}
        bars = hx.bar(vals + (i - (n - 1) / 2) * width, counts, width=width, color=colour(i))
        hx.bar_label(bars, fontsize=6)
    ax.set_xlabel("t [s] (trigger instant)")
    ax.set_ylabel("d [steps]")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper left")
    hx.set_xlabel("d [steps]")
    hx.set_ylabel("triggers (log scale)")
    hx.set_yscale("log")
    hx.set_ylim(bottom=0.7)  # a bar of one trigger stays visible
    fig.suptitle(title or "Fig. 6: trigger intervals d over time", fontsize=10)
    return _save(fig, out, {"labels": list(flags), "ones": ones, "trigger_steps": steps,
                            "d_hist": hists}, margins="trigger_instants")


# --- audit figures --------------------------------------------------------------------


def fig_lemma2(out: Path, rows: Sequence[Mapping[str, Cell]], title: str = "") -> Figure:
    """Lemma 2 (12): per trigger interval, the measured open-loop error
    ``||s_{k_i+j} - s_hat(k_i+j|k_i)||`` [px] (solid) against the bound (dashed) over the
    steps ``k_i + j``, and all errors against j with the bound curve; log scale.
    ``rows`` are the lemma2 audit rows of one source (k_i, j, error_px, bound_px)."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    by_k: dict[int, list[Mapping[str, Cell]]] = {}
    for r in rows:
        by_k.setdefault(int(r["k_i"]), []).append(r)
    xs: list[float] = []  # every interval in one line, NaN between intervals (fast to draw)
    es: list[float] = []
    bs: list[float] = []
    for k_i, rs in sorted(by_k.items()):
        for r in sorted(rs, key=lambda r: int(r["j"])):
            xs.append(k_i + int(r["j"]))
            es.append(max(float(r["error_px"]), TINY))
            bs.append(float(r["bound_px"]))
        xs.append(np.nan)
        es.append(np.nan)
        bs.append(np.nan)
    ax.plot(xs, es, "-o", color="tab:blue", ms=2.5, lw=1.0, label="measured")
    ax.plot(xs, bs, "--_", color="tab:red", lw=0.9, ms=8, label="bound (12)")
    err = np.array([max(float(r["error_px"]), TINY) for r in rows], dtype=float)
    js = np.array([int(r["j"]) for r in rows], dtype=int)
    bound = {int(r["j"]): float(r["bound_px"]) for r in rows}
    held = np.array([float(r["error_px"]) <= float(r["bound_px"]) for r in rows], dtype=bool)
    bx.plot(js[held], err[held], "o", color="tab:blue", ms=3, label="within bound")
    bx.plot(js[~held], err[~held], "x", color="tab:red", ms=5, label="above bound")
    if bound:
        jj = sorted(bound)
        bx.plot(jj, [bound[j] for j in jj], "--_", color="tab:red", ms=14, label="bound (12)")
    for a in (ax, bx):
        a.set_yscale("log")
        a.set_ylabel("error [px]")
    ax.set_xlabel("step k")
    bx.set_xlabel("j (steps after the trigger)")
    bx.legend(fontsize=7)
    fig.suptitle(title or "Lemma 2 (12): open-loop error against the bound", fontsize=10)
    data: FigData = {"points": len(rows), "intervals": len(by_k), "violations": int((~held).sum()),
            "max_ratio": float(max((float(r["error_px"]) / float(r["bound_px"])
                                    for r in rows), default=float("nan")))}
    return _save(fig, out, data, margins="lemma2")


def fig_residuals(out: Path, residuals: Mapping[str, F64], xi_bar: float, dt: float,
                  title: str = "") -> Figure:
    """One-step residuals ``||s_{k+1} - f(s_k, V_k)||`` [px] over time [s] per source
    (``label -> (steps-1,)``, NaN where lost), against the assumed ``xi_bar`` [px]; log
    scale. ``data["over"][label]`` counts the residuals above xi_bar."""
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    over: dict[str, int] = {}
    for i, (label, r) in enumerate(residuals.items()):
        t = np.arange(len(r)) * dt
        ax.plot(t, np.maximum(r, TINY), "-o", color=colour(i), lw=1.0, ms=2, label=label)
        over[label] = int(np.count_nonzero(np.isfinite(r) & (r > xi_bar)))
    ax.axhline(max(xi_bar, TINY), color="k", ls="--", lw=1.0, label=f"xi_bar = {xi_bar:.3g} px")
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("residual [px]")
    ax.legend(fontsize=7)
    ax.set_title(title or "(8): one-step residuals against xi_bar", fontsize=10)
    return _save(fig, out, {"labels": list(residuals), "over": over, "xi_bar_px": xi_bar},
                 margins="residuals")


def fig_energy(out: Path, breakdowns: Mapping[str, Mapping[str, float]],
               title: str = "") -> Figure:
    """A stacked horizontal bar per log of the energy breakdown [J] (vta, mpc, idle,
    locomotion, camera, in the order of the first log); the
    legend sits beside the bars, outside the axes."""
    labels = list(breakdowns)
    comps: list[str] = []
    for b in breakdowns.values():
        comps.extend(c for c in b if c not in comps)
    fig, ax = plt.subplots(figsize=(8.0, 1.6 + 0.28 * max(len(labels), 1)))
    left = np.zeros(len(labels))
    y = np.arange(len(labels))
    for i, c in enumerate(comps):
        vals = np.array([float(breakdowns[lb].get(c, 0.0)) for lb in labels])
        ax.barh(y, vals, left=left, color=colour(i), label=c)
        left = left + vals
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("energy [J]")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(title or "energy breakdown", fontsize=10)
    data: FigData = {"labels": labels, "components": comps,
            "totals": {lb: float(t) for lb, t in zip(labels, left, strict=True)}}
    return _save(fig, out, data, tight_box=True)
