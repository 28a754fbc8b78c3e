"""Does a replay reproduce its recording?

``reproduced`` means: at every step the same trigger instants and the same d, the
features the MPC used within ``TOL_ABS`` [px], the inputs within ``TOL_ABS`` [m/s, rad/s]
and J* within ``TOL_REL`` relative. A step where either decision has a trigger margin
within ``tie_eps`` of zero (``Decision.ties``) and d differs is a *tie*: it is reported,
not failed, and the comparison stops there (the runs legitimately part). The first
mismatch otherwise is ``diverged_at_step`` with what differed and by how much.

:class:`CommandDiff` compares, on any replay, the replay's command with the input the robot
received (``StepRecord.received``: a bag's twist topic, a log's recorded command).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from replay.plants.logplant import LogPlant
from replay.types import F64, JsonDict, Observation, StepRecord

TOL_ABS = 1e-6
TOL_REL = 1e-6


class Differs(StrEnum):
    """What differs first between a replayed step and its logged step."""

    TRIGGER = "trigger"  # one run triggered, the other did not
    FEATURES = "features"  # the features the MPC used
    D = "d"  # the trigger decision's d (a tie when a margin is within tie_eps)
    DECISION = "decision"  # a decision in one run only
    INPUTS = "inputs"  # the plan's inputs
    COST = "cost"  # J*
    COMMAND = "command"  # the applied input


@dataclass(frozen=True)
class Mismatch:
    """The first difference of one step: what differs and by how much (a sentence)."""

    what: Differs
    text: str


@dataclass
class Comparison:
    """The verdict (see the module docstring) and the shadow statistics."""

    compared_steps: int = 0
    diverged_at_step: int | None = None
    divergence: str = ""
    divergence_kind: Differs | None = None
    tie_at_step: int | None = None
    max_feature_diff_px: float = 0.0
    max_input_diff: float = 0.0
    max_cost_rel_diff: float = 0.0
    command_diffs: list[float] = field(default_factory=list)

    @property
    def reproduced(self) -> bool:
        return self.diverged_at_step is None

    def to_dict(self) -> JsonDict:
        cd = np.asarray(self.command_diffs) if self.command_diffs else np.zeros(1)
        return {
            "compared_steps": self.compared_steps,
            "diverged_at_step": self.diverged_at_step,
            "divergence": self.divergence,
            "divergence_kind": None if self.divergence_kind is None else str(self.divergence_kind),
            "tie_at_step": self.tie_at_step,
            "max_feature_diff_px": self.max_feature_diff_px,
            "max_input_diff": self.max_input_diff,
            "max_cost_rel_diff": self.max_cost_rel_diff,
            "command_diff_mean": float(cd.mean()),
            "command_diff_max": float(cd.max()),
        }


def _diff(a: F64 | None, b: F64 | None) -> float:
    if a is None or b is None:
        return 0.0 if a is None and b is None else float("inf")
    aa, bb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if aa.shape != bb.shape:
        return float("inf")
    both_nan = np.isnan(aa) & np.isnan(bb)
    return float(np.max(np.where(both_nan, 0.0, np.abs(aa - bb)), initial=0.0))


class CommandDiff:
    """A sink: per step with a received input, ``max_j |V_j - V_received_j|`` [m/s or rad/s]
    (the largest component difference) between the replay's command and the received one.
    ``diffs``: figures collected already (a :class:`ReproductionSink`'s ``command_diffs``)."""

    def __init__(self, diffs: list[float] | None = None) -> None:
        self.diffs: list[float] = list(diffs or [])

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        if rec.received is not None:
            self.diffs.append(_diff(rec.command, rec.received))

    def to_dict(self) -> JsonDict:
        """``steps`` (with a received input), ``max`` and ``median`` (None without steps)."""
        a = np.asarray(self.diffs, dtype=float)
        return {"steps": int(a.size), "max": float(a.max()) if a.size else None,
                "median": float(np.median(a)) if a.size else None}

    def describe(self) -> str:
        d = self.to_dict()
        if not d["steps"]:
            return "no step had a received twist"
        return (f"{d['steps']} steps with a received twist; the replay's command differs from "
                f"it by {d['median']:.3g} (median) / {d['max']:.3g} (max) m/s or rad/s, the "
                "largest component")


class ReproductionSink:
    """Compares each replayed step with the log plant's logged step."""

    def __init__(self, plant: LogPlant, strict: bool) -> None:
        self.plant = plant
        self.strict = strict  # compare decisions (same configuration) or only commands
        self.cmp = Comparison()
        self._stopped = False

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        logged = self.plant.logged
        if logged is None:
            return
        self.cmp.command_diffs.append(_diff(rec.command, rec.received))
        if not self.strict or self._stopped:
            return
        self.cmp.compared_steps += 1
        why = self._mismatch(rec, logged)
        if why is not None:
            tie = any(d is not None and d.ties > 0 for d in (rec.decision, logged.decision))
            if tie and why.what is Differs.D:
                self.cmp.tie_at_step = rec.k
            else:
                self.cmp.diverged_at_step = rec.k
                self.cmp.divergence = why.text
                self.cmp.divergence_kind = why.what
            self._stopped = True

    def _mismatch(self, rec: StepRecord, logged: StepRecord) -> Mismatch | None:
        c = self.cmp
        if rec.triggered != logged.triggered:
            return Mismatch(Differs.TRIGGER,
                            f"trigger: replay {rec.triggered}, log {logged.triggered}")
        if (rec.measured is None) != (logged.measured is None):
            return Mismatch(Differs.FEATURES, "features present in one run only")
        fd = _diff(rec.measured, logged.measured)
        c.max_feature_diff_px = max(c.max_feature_diff_px, fd)
        if fd > TOL_ABS:
            return Mismatch(Differs.FEATURES, f"features differ by {fd:.3g} px")
        if rec.decision is not None and logged.decision is not None:
            if rec.decision.d != logged.decision.d:
                return Mismatch(Differs.D, f"d differs: replay {rec.decision.d}, log "
                                f"{logged.decision.d}")
        elif (rec.decision is None) != (logged.decision is None):
            return Mismatch(Differs.DECISION, "decision present in one run only")
        if rec.plan is not None and logged.plan is not None:
            idf = _diff(rec.plan.inputs, logged.plan.inputs)
            c.max_input_diff = max(c.max_input_diff, idf)
            if idf > TOL_ABS:
                return Mismatch(Differs.INPUTS, f"plan inputs differ by {idf:.3g}")
            rel = abs(rec.plan.cost - logged.plan.cost) / max(abs(logged.plan.cost), 1e-300)
            c.max_cost_rel_diff = max(c.max_cost_rel_diff, rel)
            if rel > TOL_REL:
                return Mismatch(Differs.COST, f"J* differs by {rel:.3g} relative")
        cd = _diff(rec.command, logged.command)
        if cd > TOL_ABS:
            return Mismatch(Differs.COMMAND, f"command differs by {cd:.3g}")
        return None
