"""The report's interactive figures: plotly.js figure specs (``{"data", "layout"}``) as
plain JSON, written as small ``.js`` files that the page loads lazily.

The same figures as :mod:`verify.report.plots` (which keeps the static PNG copies): feature
errors (Fig. 4), image-plane trajectories (Fig. 5), trigger intervals d over time with
the histogram of d (Fig. 6), the Lemma 2 open-loop error against its bound per interval,
the one-step residuals against xi_bar and the energy per component. plotly.js itself is
bundled once in the report folder (``assets/plotly.min.js``, copied from the ``plotly``
wheel): zoom, hover values and toggling traces work offline.

A figure file is one call ``stibvsFigure("<id>", {...});``: ``<script>`` files load from a
copied folder opened as ``file://`` where ``fetch`` of JSON would be refused.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TypedDict

import numpy as np
from numpy.typing import ArrayLike

from replay.types import F64, Cell, JsonDict, JsonValue
from verify.errors import VerifyError
from verify.report.plots import COLOURS, TINY, trigger_intervals


class Spec(TypedDict):
    """A plotly.js figure: its traces and its layout, as plain JSON."""

    data: list[JsonValue]
    layout: JsonDict


DIGITS = 5  # significant digits kept in the figure data


def plotly_js() -> Path:
    """The ``plotly.min.js`` shipped in the ``plotly`` wheel's package data."""
    import importlib.util

    spec = importlib.util.find_spec("plotly")
    if spec is None or spec.origin is None:
        raise VerifyError("the report needs the plotly package (pip install plotly)")
    return Path(spec.origin).parent / "package_data" / "plotly.min.js"


def _num(x: float) -> float | None:
    if not math.isfinite(x):
        return None
    return float(f"{x:.{DIGITS}g}")


def _list(a: ArrayLike) -> list[JsonValue]:
    return [_num(float(x)) for x in np.asarray(a, dtype=float).ravel()]


def _layout(title: str, xlabel: str, ylabel: str, xaxis: JsonDict | None = None,
            yaxis: JsonDict | None = None, legend: JsonDict | None = None,
            **kw: JsonValue) -> JsonDict:
    """The common layout; ``xaxis``, ``yaxis`` and ``legend`` add to its axes and legend,
    ``kw`` sets (or adds) top-level keys."""
    out: JsonDict = {
        "title": {"text": title, "font": {"size": 14}}, "height": 380,
        "margin": {"l": 60, "r": 20, "t": 40, "b": 50}, "hovermode": "closest",
        "xaxis": {"title": {"text": xlabel}, **(xaxis or {})},
        "yaxis": {"title": {"text": ylabel}, **(yaxis or {})},
        "legend": {"font": {"size": 10}, **(legend or {})},
        "colorway": [_hex(c) for c in COLOURS]}
    out.update(kw)
    return out


def _hex(name: str) -> str:
    from matplotlib.colors import to_hex

    return str(to_hex(name))


def feature_errors(errors: Mapping[str, F64], dt: float, title: str) -> Spec:
    """Fig. 4: ``s - s*`` [px] of every coordinate over time [s] (u solid, v dotted), one
    legend entry per log (click it to hide the log's 2n traces; hover names the
    coordinate)."""
    data: list[JsonValue] = []
    for i, (label, e) in enumerate(errors.items()):
        t = _list(np.arange(e.shape[0]) * dt)
        for c in range(e.shape[1]):
            name = f"{'uv'[c % 2]}{c // 2 + 1}"
            data.append({"type": "scatter", "mode": "lines", "x": t, "y": _list(e[:, c]),
                         "name": label, "legendgroup": label, "showlegend": c == 0,
                         "hovertemplate": f"{name}: %{{y}} px at %{{x}} s<extra>{label}</extra>",
                         "line": {"width": 1.2, "color": _hex(COLOURS[i % len(COLOURS)]),
                                  "dash": ("solid", "dot")[c % 2]}})
    return {"data": data, "layout": _layout(title, "t [s]", "s - s* [px]")}


def image_trajectories(features: Mapping[str, F64], goal: Sequence[float],
                       u_bounds: Sequence[float], v_bounds: Sequence[float],
                       title: str) -> Spec:
    """Fig. 5: the image-plane trajectories [px] (v down), the border and s*."""
    u0, u1 = float(u_bounds[0]), float(u_bounds[1])
    v0, v1 = float(v_bounds[0]), float(v_bounds[1])
    data: list[JsonValue] = [
        {"type": "scatter", "mode": "lines", "x": [u0, u1, u1, u0, u0],
         "y": [v0, v0, v1, v1, v0], "name": "border", "line": {"color": "#000", "width": 1}}]
    for i, (label, s) in enumerate(features.items()):
        xs: list[JsonValue] = []
        ys: list[JsonValue] = []
        for p in range(s.shape[1] // 2):
            xs += [*_list(s[:, 2 * p]), None]
            ys += [*_list(s[:, 2 * p + 1]), None]
        data.append({"type": "scatter", "mode": "lines", "x": xs, "y": ys, "name": label,
                     "line": {"width": 1.2, "color": _hex(COLOURS[i % len(COLOURS)])}})
    g = np.asarray(goal, dtype=float)
    data.append({"type": "scatter", "mode": "markers", "x": _list(g[0::2]),
                 "y": _list(g[1::2]), "name": "goal s*",
                 "marker": {"symbol": "star", "size": 11, "color": "#000"}})
    lay = _layout(title, "u [px]", "v [px]",
                  yaxis={"autorange": "reversed", "scaleanchor": "x"}, height=460)
    return {"data": data, "layout": lay}


def trigger(flags: Mapping[str, F64], dt: float, title: str) -> Spec:
    """Fig. 6: d_i [steps] at each trigger instant over time [s] (left) and the
    histogram of d (right, log scale, counts on the bars: a few long intervals stay
    visible beside hundreds of d = 1), one colour per log."""
    data: list[JsonValue] = []
    most = 1
    for i, (label, f) in enumerate(flags.items()):
        ks, ds = trigger_intervals(f)
        most = max([most, *np.unique(ds, return_counts=True)[1]]) if ds else most
        col = _hex(COLOURS[i % len(COLOURS)])
        data.append({"type": "scatter", "mode": "lines+markers", "x": _list(np.asarray(ks) * dt),
                     "y": [*ds], "name": f"{label} ({len(ks)} triggers)", "legendgroup": label,
                     "line": {"shape": "hv", "width": 0.8, "color": col},
                     "marker": {"size": 4, "color": col},
                     "hovertemplate": "t = %{x} s<br>d = %{y}<extra>" + label + "</extra>"})
        data.append({"type": "histogram", "x": [*ds], "name": f"{label}: d histogram",
                     "legendgroup": label, "showlegend": False, "marker": {"color": col},
                     "xaxis": "x2", "yaxis": "y2", "xbins": {"size": 1},
                     "texttemplate": "%{y}", "textposition": "outside"})
    lay = _layout(
        title, "t [s] (trigger instant)", "d [steps]", xaxis={"domain": [0.0, 0.66]},
        yaxis={"rangemode": "tozero"}, legend={"orientation": "h", "y": -0.2},
        barmode="group",
        xaxis2={"domain": [0.74, 1.0], "title": {"text": "d [steps]"}, "dtick": 1},
        yaxis2={"anchor": "x2", "title": {"text": "triggers (log scale)"}, "type": "log",
                "range": [-0.15, math.log10(most) + 0.35]})  # log10 units: 0.7 .. 2x
    return {"data": data, "layout": lay}


def lemma2(rows: Sequence[Mapping[str, Cell]], title: str) -> Spec:
    """Lemma 2 (12): the measured open-loop error [px] of each interval against the
    bound (dashed) over the steps ``k_i + j``; log scale, one gap between intervals."""
    by_k: dict[int, list[Mapping[str, Cell]]] = {}
    for r in rows:
        by_k.setdefault(int(r["k_i"]), []).append(r)
    xs: list[JsonValue] = []
    err: list[JsonValue] = []
    bnd: list[JsonValue] = []
    text: list[JsonValue] = []
    for k_i, rs in sorted(by_k.items()):
        for r in sorted(rs, key=lambda r: int(r["j"])):
            xs.append(k_i + int(r["j"]))
            err.append(_num(max(float(r["error_px"]), TINY)))
            bnd.append(_num(float(r["bound_px"])))
            text.append(f"k_i = {k_i}, j = {int(r['j'])}, ratio {float(r['ratio']):.3g}")
        xs.append(None)
        err.append(None)
        bnd.append(None)
        text.append("")
    data: list[JsonValue] = [
            {"type": "scatter", "mode": "lines+markers", "x": xs, "y": err, "text": text,
             "name": "measured open-loop error", "marker": {"size": 4},
             "line": {"width": 1, "color": "#1f77b4"}},
            {"type": "scatter", "mode": "lines", "x": xs, "y": bnd, "name": "bound (12)",
             "line": {"width": 1, "dash": "dash", "color": "#d62728"}}]
    lay = _layout(title, "step k", "error [px]", yaxis={"type": "log"})
    return {"data": data, "layout": lay}


def residuals(res: Mapping[str, F64], xi_bar: float, dt: float, title: str) -> Spec:
    """(8): the one-step residuals [px] per source over time [s] against xi_bar."""
    data: list[JsonValue] = []
    n = 0
    for label, r in res.items():
        n = max(n, len(r))
        data.append({"type": "scatter", "mode": "lines+markers", "name": label,
                     "x": _list(np.arange(len(r)) * dt), "y": _list(np.maximum(r, TINY)),
                     "marker": {"size": 3}, "line": {"width": 1}})
    data.append({"type": "scatter", "mode": "lines", "x": [0.0, _num(max(n - 1, 0) * dt)],
                 "y": [_num(max(xi_bar, TINY))] * 2, "name": f"xi_bar = {xi_bar:.3g} px",
                 "line": {"color": "#000", "dash": "dash", "width": 1}})
    lay = _layout(title, "t [s]", "residual [px]", yaxis={"type": "log"})
    return {"data": data, "layout": lay}


def energy(breakdowns: Mapping[str, Mapping[str, float]], title: str) -> Spec:
    """The energy breakdown [J] per log, stacked horizontal bars, legend below."""
    labels = list(breakdowns)
    comps: list[str] = []
    for b in breakdowns.values():
        comps.extend(c for c in b if c not in comps)
    data: list[JsonValue] = [
            {"type": "bar", "orientation": "h", "name": c, "y": [*labels],
             "x": [_num(float(breakdowns[lb].get(c, 0.0))) for lb in labels],
             "hovertemplate": "%{y}: %{x} J<extra>" + c + "</extra>"} for c in comps]
    height = int(160 + 22 * max(len(labels), 1))
    lay = _layout(title, "energy [J]", "", yaxis={"autorange": "reversed", "automargin": True},
                  legend={"orientation": "h", "y": -80.0 / height - 0.05,
                          "traceorder": "normal"},
                  barmode="stack", height=height)
    return {"data": data, "layout": lay}


def figure_script(fig_id: str, spec: Spec) -> str:
    """The ``.js`` file of one figure (see the module docstring)."""
    body = json.dumps(spec, separators=(",", ":"), allow_nan=False)
    return f"stibvsFigure({json.dumps(fig_id)},{body});\n"
