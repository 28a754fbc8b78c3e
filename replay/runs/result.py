"""What ``stibvs-replay`` asks of an input (:class:`ReplayRequest`) and what one replay
gives back (:class:`ReplayResult`), for our logs and for bags alike."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from replay.config.topicmap import TopicFlags
from replay.config.validate import Overrides
from replay.engine.summary import RunResult
from replay.runs.cpus import CpuChoice
from replay.runs.reproduce import CommandDiff, Comparison
from replay.types import JsonDict


@dataclass
class ReplayResult:
    """The outcome of one replay: the run's summary, the verdict, what was chosen."""

    log: str
    policy: str
    recorded_policy: str
    plant: str
    result: RunResult
    reproduced: bool | None
    comparison: Comparison | None
    notes: list[str] = field(default_factory=list)
    output: str | None = None
    decoded: int | None = None  # frames that decoded (None: not counted by this plant)
    decode_failures: int = 0  # frames that did not (each a bad_image event with its reason)
    no_verdict: str | None = None  # why ``reproduced`` is None for the recording's config
    command_diff: CommandDiff | None = None  # the commands against the received inputs
    cpus: CpuChoice | None = None  # the CPUs the replay used, and why

    @property
    def final_error(self) -> float | None:
        """The final error [px] when there is one: the true one, else the tracked one."""
        r = self.result
        return _finite(r.final_error_px_truth) if math.isfinite(r.final_error_px_truth) \
            else _finite(r.final_error_px_tracked)

    @property
    def tracked_nothing(self) -> bool:
        """No step had a tracked feature."""
        return self.result.tracked_steps == 0

    def nothing_line(self) -> str:
        """The one line of a replay that tracked nothing, with the first reason."""
        why = self.result.first_loss or "no frame reached the tracker"
        return f"tracked nothing in {self.result.steps} steps of {self.log}: {why}"

    def to_dict(self) -> JsonDict:
        r = self.result
        d: JsonDict = {
            "log": self.log, "policy": self.policy, "recorded_policy": self.recorded_policy,
            "plant": self.plant, "steps": r.steps, "tracked_steps": r.tracked_steps,
            "vta_calls": r.vta_calls, "mpc_solves": r.mpc_solves,
            "final_error_px_truth": _finite(r.final_error_px_truth),
            "final_error_px_tracked": _finite(r.final_error_px_tracked),
            "decoded": self.decoded, "decode_failures": self.decode_failures,
            "first_loss": r.first_loss or None,
            "reproduced": self.reproduced, "no_verdict": self.no_verdict,
            "diverged_at_step": self.comparison.diverged_at_step if self.comparison else None,
            "vta_ms_total": r.vta_ms_total, "mpc_ms_total": r.mpc_ms_total,
            "vta_calls_ahead": r.vta_calls_ahead, "vta_ms_ahead": r.vta_ms_ahead,
            "decode_ms_total": r.decode_ms_total, "reduction": r.reduction,
            "uncertified": r.uncertified, "d_hist": r.to_dict()["d_hist"], "events": dict(r.events),
            "notes": [*self.notes, *r.notes], "output": self.output,
        }
        if self.comparison is not None:
            d["comparison"] = self.comparison.to_dict()
        d["command_diff"] = self.command_diff.to_dict() if self.command_diff else None
        d["cpus"] = self.cpus.cpus if self.cpus else None
        d["cpus_reason"] = self.cpus.reason if self.cpus else None
        return d


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class ReplayRequest:
    """What ``stibvs-replay`` asks of any input format: the "what if" scenario overrides,
    the plant, the trace output, the number of steps, and for a real robot's bag the
    scenario, the topics and the marker (see :mod:`replay.config.topicmap`)."""

    overrides: Overrides = field(default_factory=dict)
    plant: str = "auto"
    output: str | None = None
    force: bool = False
    steps: int | None = None
    scenario: str | None = None
    topics: TopicFlags = field(default_factory=TopicFlags)
    desired_from_frame: int | None = None  # a bag: s* from the tracker on frame K
    desired_from_time: float | None = None  # a bag: s* from the frame at T [s]
    cpus: str = "auto"  # one of our logs: auto, 1 or 2 (replay.runs.cpus)
