"""The trade-off curve: trigger reduction against the assumed disturbance, with each
point's audit verdict.

A *point* is one closed-loop recording of the paper scenario on a plant of the registry
(``synthetic`` by default: kinematic motion, rendered dot frames, the blob tracker) with
one assumption changed:

- ``self``: the assumed ``trigger.xi_bar`` [px, at 640 px width] of (8) and (19);
- ``certified``: the margin of the scenario's xi model (``xi-model.toml``): every figure
  of the model (``eps_trk``, ``eps_trk_goal``, ``xi0``, ``k1``, ``k2``, and the parts'
  ``depth_rel``, ``twist_error``, ``eps_view``) is the fit times ``1 + margin``, so a new
  margin rescales them by ``(1 + margin) / (1 + old margin)``.

Each point is recorded into an MCAP log (:func:`replay.runs.record.record_run`), read
back with the audit tracking on every frame (:func:`verify.load.load_history`) and
audited: for ``self`` the ``assumption`` audit of (8) (``verify.audits.paper``: every tracked
one-step residual within xi_bar), for ``certified`` the ``xi_model`` and
``certificates`` audits (``verify.audits.certificates``, which check the truth too). The verdict
is ``held`` when they pass; for ``self`` also no true one-step residual may exceed xi_bar
(the synthetic plant renders only the frames the controller uses, so the audit tracking
sees consecutive frames only where the controller triggered twice in a row: the ground
truth covers every step pair).
The points run in parallel on a ``dask.distributed.LocalCluster(n_workers=2,
threads_per_worker=1, processes=True)`` (the report's Dask path), or serially in the
parent with ``scheduler="serial"``.

``python -m verify.workflows.tradeoff -o out/tradeoff`` writes ``tradeoff.csv`` there and
the figure ``docs/figures/tradeoff.png`` (``--figure``).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from replay.config.scenario import Scenario, load_scenario, scaled
from replay.config.validate import TomlValue
from replay.config.ximodel import XiModel
from replay.plants.registry import make_plant
from replay.resources import builtin
from replay.runs.record import record_run
from verify.audits.certificates import policy_audits
from verify.audits.paper import run_audits
from verify.errors import VerifyError, resolved
from verify.load import load_history
from verify.report.build import dask_client

if TYPE_CHECKING:  # typeshed's protocol of dataclass instances (what asdict takes)
    from _typeshed import DataclassInstance

PAPER = builtin("scenarios", "paper")
FIGURE = Path("docs") / "figures" / "tradeoff.png"  # relative to the current folder
#: assumed xi_bar [px] of the self policy (the scenario's own 1.12 px among them)
SELF_XI = (10.0, 1.12, 0.1, 0.01, 0.001, 1e-4, 1e-5)
#: margins of the certified policy's xi model (the shipped model has 0.2)
CERT_MARGINS = (-0.99, -0.95, -0.9, -0.8, -0.5, 0.0, 0.2, 0.5, 1.0)
#: the audits behind a point's verdict, per policy
VERDICT = {"self": ("assumption",), "certified": ("xi_model", "certificates")}


@dataclass(frozen=True)
class Point:
    """One run of the sweep: ``assumption`` is xi_bar [px] (``self``) or the xi model's
    margin [-] (``certified``)."""

    policy: str
    assumption: float
    plant: str = "synthetic"
    width: int = 640
    steps: int = 911


@dataclass(frozen=True)
class PointResult:
    """A point's counts and audit verdict (one CSV row)."""

    policy: str
    assumption: float
    plant: str
    width: int
    steps: int
    vta_calls: int
    reduction: float
    uncertified: int
    final_error_px_truth: float
    verdict: str  # "held" or "violated"
    failed_audits: str
    max_residual_px: float  # tracked one-step residual, max (the assumption audit) [px]
    truth_max_residual_px: float  # the same from the ground truth [px]
    truth_over_xi_bar: int  # true one-step residuals above the assumed xi_bar (self)
    violations: int  # over-xi_bar residuals (self) or violated beta_j + model excesses
    wall_s: float


def with_margin(model: XiModel, margin: float) -> XiModel:
    """``model`` refitted at another margin: its figures times (1 + margin) / (1 + its
    margin); ``margin`` > -1 (a negative margin shrinks the fit below the data)."""
    if margin <= -1.0:
        raise VerifyError(f"margin {margin}: must be > -1")
    f = (1.0 + margin) / (1.0 + model.margin)
    goal = model.eps_trk_goal * f if model.eps_trk_goal >= 0.0 else model.eps_trk_goal
    return model.model_copy(update={
        "eps_trk": model.eps_trk * f, "xi0": model.xi0 * f, "k1": model.k1 * f,
        "k2": model.k2 * f, "eps_trk_goal": goal, "margin": max(margin, 0.0),
        "depth_rel": model.depth_rel * f,
        "twist_error": tuple(x * f for x in model.twist_error),
        "eps_view": tuple(x * f if x >= 0.0 else x for x in model.eps_view)})


def point_scenario(sc: Scenario, p: Point) -> Scenario:
    """``sc`` with the point's policy, assumption, steps and width (the assumption is
    given at the scenario's width and scaled with the image, like ``--width``)."""
    trig: dict[str, TomlValue] = {"policy": p.policy}
    if p.policy == "self":
        trig["xi_bar"] = p.assumption
    elif p.policy != "certified":
        raise VerifyError(f"policy {p.policy}: the sweep takes 'self' or 'certified'")
    out = sc.replace(trigger=trig, run={"steps": p.steps})
    if p.policy == "certified":
        if out.xi_model is None:
            raise VerifyError(f"scenario {sc.name}: no trigger.xi_model for 'certified'")
        out = out.model_copy(update={"xi_model": with_margin(out.xi_model, p.assumption)})
    return scaled(out, p.width) if p.width != sc.camera.width else out


def run_point(scenario_path: str, p: Point) -> PointResult:
    """Record the point into a temporary log, read it back, audit it (picklable: a
    worker runs it)."""
    t0 = time.perf_counter()
    sc = point_scenario(load_scenario(scenario_path), p)
    with tempfile.TemporaryDirectory(prefix="stibvs-tradeoff-") as tmp:
        log = Path(tmp) / "point.mcap"
        rec = record_run(sc, log, make_plant(p.plant, sc))
        inp = load_history(log).input
    names = VERDICT[p.policy]
    audits = run_audits(inp, names) if p.policy == "self" else policy_audits(inp)
    picked = {n: audits[n] for n in names}
    assum = audits["assumption"] if "assumption" in audits else run_audits(
        inp, ["assumption"])["assumption"]
    truth_over = int(assum.numbers.get("truth_count_over", 0.0))
    failed = sorted(n for n, a in picked.items()
                    if not a.passed or (n == "assumption" and truth_over > 0))
    viol = sum(int(a.numbers.get("violations", a.numbers.get("count_over", 0.0)))
               for a in picked.values())
    r = rec.result
    return PointResult(
        policy=p.policy, assumption=p.assumption, plant=p.plant, width=p.width, steps=r.steps,
        vta_calls=r.vta_calls, reduction=r.reduction, uncertified=r.uncertified,
        final_error_px_truth=r.final_error_px_truth, verdict="violated" if failed else "held",
        failed_audits=" ".join(failed), max_residual_px=assum.numbers["max_residual_px"],
        truth_max_residual_px=assum.numbers.get("truth_max_residual_px", float("nan")),
        truth_over_xi_bar=truth_over if p.policy == "self" else 0,
        violations=viol, wall_s=time.perf_counter() - t0)


def sweep_points(points: Sequence[Point], scenario: str | Path = PAPER,
                 scheduler: str = "local-cluster",
                 progress: Callable[[int, int], None] | None = None) -> list[PointResult]:
    """Run every point: on a Dask LocalCluster (``"local-cluster"``), a Dask scheduler
    (``"tcp://HOST:PORT"``) or in this process (``"serial"``); results in point order."""
    path = str(scenario)
    if scheduler == "serial":
        out = []
        for i, p in enumerate(points, start=1):
            out.append(run_point(path, p))
            if progress is not None:
                progress(i, len(points))
        return out
    return _sweep_dask(points, path, scheduler, progress)


def _sweep_dask(points: Sequence[Point], path: str, scheduler: str,
                progress: Callable[[int, int], None] | None) -> list[PointResult]:
    if scheduler != "local-cluster" and not scheduler.startswith("tcp://"):
        raise VerifyError(f"--scheduler {scheduler}: expected 'serial', 'local-cluster' "
                          "or tcp://HOST:PORT")
    with dask_client(scheduler) as client:
        import distributed  # installed: dask_client said so

        futs = client.map(run_point, [path] * len(points), list(points), pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        res: list[PointResult | None] = [None] * len(points)
        for done, fut in enumerate(distributed.as_completed(futs), start=1):
            res[index[fut.key]] = fut.result()
            if progress is not None:
                progress(done, len(points))
    return [r for r in res if r is not None]


def write_csv(rows: Sequence[DataclassInstance], path: Path,
              fields: Sequence[str] | None = None) -> Path:
    """Dataclass rows (``PointResult`` by default) as CSV, written to a temporary file,
    then renamed."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".csv.partial")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields or PointResult.__dataclass_fields__))
        w.writeheader()
        for r in rows:
            w.writerow(asdict(r))
    tmp.replace(path)
    return path


def read_csv(path: Path) -> list[PointResult]:
    """The rows of an earlier ``tradeoff.csv``."""
    try:
        with path.open(newline="") as fh:
            raw = list(csv.DictReader(fh))
        types = {f.name: f.type for f in dataclasses.fields(PointResult)}
        # the field types are known at run time only (by name), so the values are untyped
        conv: dict[str, Callable[[str], Any]] = {"int": int, "float": float, "str": str}
        return [PointResult(**{k: conv[str(types[k])](v) for k, v in r.items()}) for r in raw]
    except (OSError, KeyError, TypeError, ValueError) as err:
        raise VerifyError(f"{path}: not a tradeoff.csv ({err})") from err


def figure(rows: Sequence[PointResult], path: Path) -> Path:
    """Trigger reduction against the assumption, one panel per policy; marker: the audit
    verdict (filled circle: held, cross: violated)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pols = [p for p in ("self", "certified") if any(r.policy == p for r in rows)]
    fig, axes = plt.subplots(1, len(pols), figsize=(5.5 * len(pols), 4.0), squeeze=False)
    labels = {"self": "assumed xi_bar [px] (log)", "certified": "margin of the xi model [-]"}
    for ax, pol in zip(axes[0], pols, strict=True):
        for (plant, width, steps) in sorted({(r.plant, r.width, r.steps) for r in rows
                                             if r.policy == pol}):
            sel = sorted((r for r in rows if (r.policy, r.plant, r.width, r.steps)
                          == (pol, plant, width, steps)), key=lambda r: r.assumption)
            xs = [r.assumption for r in sel]
            ys = [100.0 * r.reduction for r in sel]
            line, = ax.plot(xs, ys, "-", alpha=0.6, label=f"{plant}, {width} px, {steps} steps")
            for x, y, r in zip(xs, ys, sel, strict=True):
                held = r.verdict == "held"
                ax.plot(x, y, "o" if held else "x", color=line.get_color(), ms=8,
                        mfc=line.get_color() if held else "none", mew=2)
        if pol == "self":
            ax.set_xscale("log")
        ax.set_xlabel(labels[pol])
        ax.set_ylabel("trigger reduction vs periodic [%]")
        ax.set_title(f"{pol}: o = assumption held, x = violated (audit)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path


def default_points(plant: str, width: int, steps: int) -> list[Point]:
    """The sweep: :data:`SELF_XI` for ``self``, :data:`CERT_MARGINS` for ``certified``."""
    return ([Point("self", x, plant, width, steps) for x in SELF_XI]
            + [Point("certified", m, plant, width, steps) for m in CERT_MARGINS])


def _floats(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError as err:
        raise VerifyError(f"{text!r}: expected comma-separated numbers") from err


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.workflows.tradeoff",
                                 description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("-o", "--out", default="out/tradeoff", help="folder of tradeoff.csv")
    ap.add_argument("--scenario", default="paper", help="scenario file or built-in name")
    ap.add_argument("--plant", default="synthetic")
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--steps", type=int, default=911)
    ap.add_argument("--xi", help="self: comma-separated xi_bar [px] (default: SELF_XI)")
    ap.add_argument("--margins", help="certified: comma-separated margins (default: CERT_MARGINS)")
    ap.add_argument("--scheduler", default="local-cluster",
                    help="local-cluster (Dask, 2 workers), tcp://HOST:PORT or serial")
    ap.add_argument("--merge", action="append", default=[],
                    help="an earlier tradeoff.csv whose rows join the CSV and the figure")
    ap.add_argument("--figure", default=str(FIGURE), help="the figure's path ('' for none)")
    a = ap.parse_args(argv)
    try:
        xis = _floats(a.xi) if a.xi is not None else list(SELF_XI)
        margins = _floats(a.margins) if a.margins is not None else list(CERT_MARGINS)
        points = ([Point("self", x, a.plant, a.width, a.steps) for x in xis]
                  + [Point("certified", m, a.plant, a.width, a.steps) for m in margins])
        rows = sweep_points(points, resolved("scenarios", a.scenario), a.scheduler,
                            lambda i, n: print(f"{i}/{n} points", file=sys.stderr))
        rows = [r for m in a.merge for r in read_csv(Path(m))] + rows
        csv_path = write_csv(rows, Path(a.out) / "tradeoff.csv")
        if a.figure:
            figure(rows, Path(a.figure))
    except VerifyError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for r in rows:
        print(f"{r.policy:9s} {r.assumption:<8g} {r.vta_calls:4d}/{r.steps} "
              f"{100 * r.reduction:5.1f} % {r.verdict:8s} {r.failed_audits} "
              f"max residual {r.max_residual_px:.3g} px, final {r.final_error_px_truth:.3f} px, "
              f"{r.wall_s:.0f} s")
    print(f"wrote {csv_path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
