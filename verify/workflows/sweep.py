"""Closed loops of the stack on the kinematic plant: the comparison table of the periodic
and self-triggered policies, and the sweep over the assumed xi_bar and the norm choice."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from replay.config.scenario import Scenario
from replay.engine.build import build_engine
from replay.engine.engine import HistorySink
from replay.engine.summary import RunResult
from replay.plants.kinematic import KinematicPlant
from replay.stack.scene import build_scene
from replay.types import StepRecord

SWEEP_XI = (5.0, 1.0, 0.5, 0.1, 0.01, 0.001)
SWEEP_NORMS = ("literal", "squared")


def run_kinematic(
    sc: Scenario, policy: str | None = None, keep: bool = False
) -> tuple[RunResult, list[StepRecord]]:
    """One closed loop of ``sc`` (tracker "ideal") on the kinematic plant."""
    over = {"policy": policy} if policy else {}
    sc = sc.replace(trigger=over, run={"tracker": "ideal"})
    scene = build_scene(sc)
    engine = build_engine(sc, scene)
    hist = HistorySink()
    res = engine.run(KinematicPlant(sc, scene), sc.run.steps, sinks=[hist] if keep else [])
    return res, hist.records


@dataclass(frozen=True)
class SweepRow:
    xi_bar: float
    norm: str
    result: RunResult


def sweep(
    sc: Scenario, xis: Iterable[float] = SWEEP_XI, norms: Iterable[str] = SWEEP_NORMS
) -> list[SweepRow]:
    """The self policy for each assumed xi_bar [px] and norm choice (all else fixed)."""
    rows = []
    for norm in norms:
        for xi in xis:
            s2 = sc.replace(trigger={"xi_bar": xi, "norm": norm})
            rows.append(SweepRow(xi, norm, run_kinematic(s2, "self")[0]))
    return rows


def hist_text(h: dict[int, int]) -> str:
    """``d:count`` pairs in order of d."""
    return " ".join(f"{d}:{n}" for d, n in sorted(h.items()))
