"""What the paper's 405 of 911 triggers requires (issue 10, section 5).

A coarse grid over the parameters the paper does not publish: the input weight R (both
r_trans and r_rot times ``r_scale``), sigma and B of (19), eps0 (times ``eps0_scale``,
alpha_Ef kept at alpha_eps / 2, so times its square) and the depth z* of the
unknown-depth model (times ``z_scale``: the controller's model depth, the plant keeps
the true scene). For each setting, the ``self`` policy runs the paper scenario on the
kinematic plant (tracker "ideal": exact motion, true depth, the scenario's 0.25 px
feature noise, 911 steps) at the scenario's xi_bar, and a bisection in log xi_bar finds
the xi_bar [px] at which it makes about 405 triggers (the count falls as xi_bar does).
The best setting (largest required xi_bar) is then audited: the assumption audit (8) of
its run at that xi_bar, on the ground-truth features.

``python -m verify.workflows.paper_trigger_search -o out/paper405`` writes ``search.csv`` there.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import multiprocessing
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from replay.config.scenario import Scenario, load_scenario, scaled
from replay.engine.build import build_engine
from replay.engine.engine import HistorySink
from replay.engine.summary import RunResult
from replay.errors import StibvsError
from replay.plants.kinematic import KinematicPlant
from replay.plants.registry import make_plant
from replay.runs.record import record_run
from replay.stack.scene import build_scene
from replay.types import StepRecord
from verify.audits.paper import run_audits
from verify.audits.result import AuditResult
from verify.errors import VerifyError
from verify.history import AuditInput, make_input
from verify.load import load_history
from verify.workflows.tradeoff import write_csv

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "datasets" / "scenarios" / "paper.toml"
TARGET = 405  # the paper's ST-IBVS-MPC triggers of 911
GRID = {"r_scale": (0.1, 1.0, 10.0), "sigma": (0.5, 0.99), "B": (1.0, 0.9),
        "eps0_scale": (1.0, 2.0), "z_scale": (1.0, 1.25)}
XI_LO, XI_HI = 1e-8, 10.0  # the bisection's range of xi_bar [px]


@dataclass(frozen=True)
class Setting:
    r_scale: float = 1.0
    sigma: float = 0.5
    B: float = 1.0
    eps0_scale: float = 1.0
    z_scale: float = 1.0


@dataclass(frozen=True)
class SearchRow:
    """A setting: its triggers at the scenario's xi_bar, and the xi_bar [px] whose
    triggers came closest to :data:`TARGET` (with that count)."""

    r_scale: float
    sigma: float
    B: float
    eps0_scale: float
    z_scale: float
    triggers_at_scenario_xi: int
    xi_bar_for_target_px: float
    triggers_at_that_xi: int
    final_error_px_truth: float


def setting_scenario(sc: Scenario, s: Setting, xi_bar: float) -> Scenario:
    """``sc`` (policy self, tracker ideal) with the setting's weights and constants."""
    m, t = sc.mpc, sc.trigger
    return sc.replace(
        mpc={"r_trans": m.r_trans * s.r_scale, "r_rot": m.r_rot * s.r_scale},
        trigger={"policy": "self", "xi_bar": xi_bar, "sigma": s.sigma, "B": s.B,
                 "eps0": t.eps0 * s.eps0_scale, "alpha_ef": t.alpha_ef * s.eps0_scale ** 2},
        run={"tracker": "ideal"})


def run_setting(sc: Scenario, s: Setting, xi_bar: float,
                keep: bool = False) -> tuple[RunResult, list[StepRecord]]:
    """One closed loop on the kinematic plant; the controller's model depth is z* times
    ``s.z_scale``."""
    sc2 = setting_scenario(sc, s, xi_bar)
    scene = build_scene(sc2)
    model_scene = dataclasses.replace(scene, z_star=np.asarray(scene.z_star) * s.z_scale)
    engine = build_engine(sc2, model_scene)
    hist = HistorySink()
    res = engine.run(KinematicPlant(sc2, scene), sc2.run.steps, sinks=[hist] if keep else [])
    return res, hist.records


def search_setting(path: str, s: Setting, iters: int = 5) -> SearchRow:
    """Bisection in log xi_bar for :data:`TARGET` triggers (picklable: a worker runs it)."""
    sc = load_scenario(path)
    base = run_setting(sc, s, sc.trigger.xi_bar)[0]
    lo, hi = math.log10(XI_LO), math.log10(XI_HI)
    tried: list[tuple[int, float, RunResult]] = []
    for _ in range(max(iters, 1)):
        mid = 0.5 * (lo + hi)
        r = run_setting(sc, s, 10.0 ** mid)[0]
        tried.append((r.vta_calls, 10.0 ** mid, r))
        if r.vta_calls > TARGET:  # too many triggers: a smaller xi_bar
            hi = mid
        else:
            lo = mid
    best = min(tried, key=lambda t: abs(t[0] - TARGET))
    return SearchRow(**asdict(s), triggers_at_scenario_xi=base.vta_calls,
                     xi_bar_for_target_px=best[1], triggers_at_that_xi=best[0],
                     final_error_px_truth=best[2].final_error_px_truth)


def grid(spec: dict[str, tuple[float, ...]] = GRID) -> list[Setting]:
    keys = list(spec)
    return [Setting(**dict(zip(keys, vals, strict=True)))
            for vals in itertools.product(*(spec[k] for k in keys))]


def search(settings: Sequence[Setting], path: str | Path = PAPER,
           workers: int = 2) -> list[SearchRow]:
    """Every setting, on ``workers`` spawned processes (``concurrent.futures``)."""
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        return list(ex.map(search_setting, [str(path)] * len(settings), settings))


def audit_input(sc: Scenario, s: Setting, xi_bar: float) -> tuple[RunResult, AuditInput]:
    """The setting's run at ``xi_bar`` as an audit input (ground-truth features)."""
    res, recs = run_setting(sc, s, xi_bar, keep=True)
    sc2 = setting_scenario(sc, s, xi_bar)
    truth = np.array([r.truth.features for r in recs if r.truth is not None])
    z = np.asarray(build_scene(sc2).z_star) * s.z_scale
    return res, make_input(sc2, recs, truth, meta={"policy": "self"}, z_star=z)


def confirm(sc: Scenario, s: Setting, xi_bar: float, plant: str, width: int,
            out: Path) -> tuple[RunResult, AuditResult]:
    """One recording of the setting at ``xi_bar`` on a plant of the registry with the
    scenario's own tracker at ``width`` [px] (``z_scale`` must be 1: a plant's model depth
    is the scene's), and its assumption audit."""
    if s.z_scale != 1.0:
        raise VerifyError("--confirm: z_scale must be 1 on a recorded plant")
    sc2 = setting_scenario(sc, s, xi_bar).replace(run={"tracker": sc.run.tracker})
    sc2 = scaled(sc2, width) if width != sc.camera.width else sc2
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = record_run(sc2, out, make_plant(plant, sc2), force=True)
    return rec.result, run_audits(load_history(out).input, ["assumption"])["assumption"]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m verify.workflows.paper_trigger_search")
    ap.add_argument("-o", "--out", default="out/paper405")
    ap.add_argument("--scenario", default=str(PAPER))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--confirm", metavar="R,SIGMA,B,EPS0,Z,XI",
                    help="instead of the search: one audited run of this setting at XI [px]")
    ap.add_argument("--plant", default="sim", help="--confirm: the plant (default sim)")
    ap.add_argument("--width", type=int, default=320, help="--confirm: image width [px]")
    a = ap.parse_args(argv)
    if a.confirm:
        try:
            v = [float(x) for x in a.confirm.split(",")]
            setting = Setting(*v[:5])
            if len(v) != 6:
                raise ValueError("expected 6 numbers")
        except (TypeError, ValueError) as err:
            print(f"error: --confirm {a.confirm}: {err}", file=sys.stderr)
            return 2
        try:
            res, aud = confirm(load_scenario(a.scenario), setting, v[5], a.plant, a.width,
                               Path(a.out) / "confirm.mcap")
        except (StibvsError, OSError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"{res.vta_calls} of {res.steps} triggers, d {res.d_hist}, final "
              f"{res.final_error_px_truth:.3f} px; assumption "
              f"{'passed' if aud.passed else 'FAILED'}: {aud.summary}")
        return 0
    rows = search(grid(), a.scenario, a.workers)
    path = write_csv(rows, Path(a.out) / "search.csv", list(SearchRow.__dataclass_fields__))
    rows.sort(key=lambda r: -r.xi_bar_for_target_px)
    for row in rows[:8]:
        print(row)
    best = rows[0]
    s = Setting(best.r_scale, best.sigma, best.B, best.eps0_scale, best.z_scale)
    res, inp = audit_input(load_scenario(a.scenario), s, best.xi_bar_for_target_px)
    aud = run_audits(inp, ["assumption"])["assumption"]
    print(f"best {s}: xi_bar {best.xi_bar_for_target_px:.3g} px, {res.vta_calls} triggers; "
          f"assumption {'passed' if aud.passed else 'FAILED'}: {aud.summary}")
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
