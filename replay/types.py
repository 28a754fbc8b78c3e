"""The records the whole tool shares: what a plant shows, what the tracker found, what
the MPC planned, what the trigger decided, and one step of a run.

Records are small frozen dataclasses of numpy arrays and plain numbers. A run's history
is a sequence of :class:`StepRecord`; the recorder writes it, the replay recomputes it and
the audits are pure functions of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

#: one cell of a table row (an audit's rows, the report's logs and intervals tables)
Cell: TypeAlias = str | int | float | bool
#: one row of a table: column -> cell
Row: TypeAlias = dict[str, Cell]
#: plain JSON data, as ``json.loads`` returns it and ``json.dumps`` takes it
JsonValue: TypeAlias = (
    str | int | float | bool | list["JsonValue"] | dict[str, "JsonValue"] | None)
JsonDict: TypeAlias = dict[str, JsonValue]


@dataclass(frozen=True)
class Truth:
    """Ground truth of a simulated step (absent on a real robot's log)."""

    features: F64  # (2n,) true projection [px], paper frame
    depths: F64  # (n,) true depth of each point [m]
    t_wc: F64  # (4, 4) camera pose in the world
    t_wt: F64  # (4, 4) target pose in the world


class EventKind(StrEnum):
    """What went wrong at a step; the value is the ``kind`` of the log's event message."""

    TRACKER_LOSS = "tracker_loss"  # the VTA lost some or all points
    NO_MEASUREMENT = "no_measurement"  # nothing to solve from: zero input
    SOLVER_FAILURE = "solver_failure"  # the OCP failed: the MPC's fallback applied
    TIMESTAMP_ORDER = "timestamp_order"  # a message stamped before the previous one
    STEP_GAP = "step_gap"  # a log that skips a step
    BAD_IMAGE = "bad_image"  # a frame that does not decode
    MISSING_FRAME = "missing_frame"  # no frame within dt/2 before the step (bags)
    FRAME_SIZE = "frame_size"  # frames of another size than the camera's (bags)
    MONITOR_TRIGGER = "monitor_trigger"  # the event policy's monitor saw the tube left


@dataclass(frozen=True)
class Event:
    """One event of a step: its kind and a human-readable detail (None: no detail).

    ``kind`` is an :class:`EventKind` for the events stibvs makes; a log written by another
    tool may carry other kinds, kept as their text. Logic reads ``kind``, never ``detail``.
    """

    kind: EventKind | str
    detail: str | None = None

    def __str__(self) -> str:
        """``kind: detail`` as the log has always shown it."""
        return str(self.kind) if self.detail is None else f"{self.kind}: {self.detail}"

    @classmethod
    def of(cls, kind: str, detail: str | None = None) -> Event:
        """An event whose ``kind`` is an :class:`EventKind` when it names one."""
        known = kind in EventKind.__members__.values()
        return cls(EventKind(kind) if known else kind, detail)


@dataclass(frozen=True)
class Observation:
    """What the plant shows at step k (before the controller acts)."""

    k: int
    t_ns: int  # simulation time k * dt [ns]
    image: NDArray[np.uint8] | None = None  # BGR or mono, as logged
    features: F64 | None = None  # measured features, for plants without images [px]
    depths: F64 | None = None  # measured depths for the known-depth model [m]
    truth: Truth | None = None
    decode_ms: float = 0.0  # time spent decoding the image (not VTA time)
    events: tuple[Event, ...] = ()  # plant-side events (missing frame, bad image)
    tracked_ahead: TrackedAhead | None = None  # a VTA call made on this frame elsewhere


@dataclass(frozen=True)
class TrackResult:
    """Output of one VTA call."""

    features: F64  # (2n,) [px], paper frame (origin at the image centre); NaN where invalid
    valid: tuple[bool, ...]  # per point
    status: str  # "ok", "partial", "lost" or "bad_image"
    ms: float  # wall time of the call [ms]
    cpu_ms: float = 0.0  # process CPU time of the call [ms]
    reason: str = ""  # why points were lost ("marker 3 not found", "frame 1280x720 ..."), if known

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass(frozen=True)
class TrackedAhead:
    """A VTA call made ahead of the engine, in another process, on the same frame (a log
    replay on two CPUs: :mod:`replay.engine.track_ahead`): ``result`` of the tracker ``tracker``
    (the engine's tracker's token) with the prediction whose float64 bytes are
    ``predicted`` (None: no prediction). The engine takes it in place of its own call only
    when its tracker and its prediction's bytes are these: the call it would make.
    ``depths``: the estimated depths [m] of the features that call measured
    (``mpc.depth = "estimated"``), None where the other process did not compute them."""

    tracker: int
    predicted: bytes | None
    result: TrackResult
    depths: F64 | None = None


@dataclass(frozen=True)
class Plan:
    """Result of one OCP (9a)-(9d) solve: the solver's output as data, never an exception."""

    inputs: F64  # (N, 6) V*(k+j|k), j = 0..N-1 [m/s, rad/s]
    states: F64  # (N+1, 2n) s_hat(k+j|k), j = 0..N [px]
    cost: float  # J* as solved (with the soft-terminal penalty, if any)
    cost_nominal: float  # J of (9a) on the returned plan, without any penalty
    success: bool
    status: str  # the solver's own status text, or the fallback taken
    iterations: int
    solve_ms: float  # wall time of the whole call [ms]
    cpu_ms: float  # process CPU time of the whole call [ms]
    terminal_active: bool  # (9d) binding or violated at the solution
    terminal_met: bool  # e_N' P e_N <= alpha_Ef (+1e-9 relative)
    terminal_value: float  # e_N' P e_N [cost units]
    fallback: str = ""  # "" (the solver's plan), "shifted" or "zero"
    backend: str = ""


@dataclass(frozen=True)
class TriggerTerms:
    """Every term of condition (19) for each candidate d = 1..N-1 (index d-1)."""

    d: tuple[int, ...]
    l_q: tuple[float, ...]
    l_s: tuple[float, ...]
    l_p: tuple[float, ...]
    ce_term: tuple[float, ...]  # C_E C_f^{N-d} xi_bar
    rhs: tuple[float, ...]  # right-hand side of (19)
    margin: tuple[float, ...]  # sigma L_Q - rhs; (19) holds where >= 0
    holds: tuple[bool, ...]


@dataclass(frozen=True)
class Certificate:
    """The certificate of one ``certified`` trigger (``replay.stack.certify``).

    ``beta[j]`` bounds ``||s_true(k_i+j) - s_hat(k_i+j|k_i)||`` [px] for j = 0..d (Lemma 2,
    tight); ``cf[j]`` and ``xi[j]`` are C_f(j) and xi_bar(V_j) of its recursion, j = 0..d-1.
    """

    #: "approach" (the plan's inputs), "hold" (V = 0 near s*) or "rest" (V = 0 where the
    #: plan rests away from s*)
    phase: str
    bound: str  # what limited d: horizon, image, decrease, eps_hold, d_max, none
    error_px: float  # ||e_hat(k_i)|| = ||s(k_i) - s*|| as measured [px]
    eps_trk: float  # the tracker's error bound, beta_0 [px]
    beta: tuple[float, ...]  # j = 0..d [px]
    cf: tuple[float, ...]  # C_f(j), j = 0..d-1
    xi: tuple[float, ...]  # xi_bar(V_j), j = 0..d-1 [px]
    margin: tuple[float, ...] = ()  # tight decrease margin for d = 1..N-1 (approach)
    image_slack: tuple[float, ...] = ()  # tube to the bounds (7), j = 0..d [px]; < 0 out
    #: the hold's certified bound on the true error ``||s_true - s*||`` [px]: the hold
    #: tolerance (hold), the measured error plus it (rest)
    eps_hold: float = 0.0
    model: str = ""  # digest of the xi model


#: the certificate phases that hold V = 0 from the trigger on
HOLD_PHASES = ("hold", "rest")


@dataclass(frozen=True)
class Decision:
    """A trigger policy's answer: apply d inputs open loop, then trigger again."""

    d: int
    policy: str
    certified: bool  # (19) holds at d, so (20) guarantees J* decreases
    d_largest: int = 1  # the largest d with (19) ("self")
    d_first: int = 1  # the last d before the first failure of (19) ("self-first")
    ties: int = 0  # candidates with |margin| <= tie_eps
    terms: TriggerTerms | None = None
    hold: bool = False  # apply V = 0 from the trigger on (the plan's inputs unused)
    certificate: Certificate | None = None


@dataclass(frozen=True)
class Applied:
    """What the plant did with the command."""

    achieved: F64 | None = None  # achieved camera twist [m/s, rad/s], if measured
    joint_names: tuple[str, ...] = ()
    joint_positions: F64 | None = None
    joint_velocities: F64 | None = None
    power_w: float | None = None  # locomotion power over the step [W], if modelled


@dataclass(frozen=True)
class StepRecord:
    """One control step k: the observation, and, at a trigger, the VTA, OCP and decision."""

    k: int
    t_ns: int
    triggered: bool
    command: F64  # (6,) the input the controller applied during [k, k+1)
    track: TrackResult | None = None
    measured: F64 | None = None  # features the MPC used (tracked, gaps filled by prediction)
    depths: F64 | None = None  # depths the model used at this trigger [m]
    plan: Plan | None = None
    decision: Decision | None = None
    applied: Applied | None = None
    truth: Truth | None = None
    decode_ms: float = 0.0
    events: tuple[Event, ...] = field(default=())
    #: (6,) the input the robot really received during [k, k+1), when the plant knows it
    #: (a real robot's twist topic, the recorded command under a shadow replay) [m/s, rad/s]
    received: F64 | None = None
    monitor: TrackResult | None = None  # the event policy's per-frame monitor (no trigger)
    #: (m, 6) at a trigger with ``trigger.actuation = "plant"``: the twists the plant's
    #: kinematic model realises for the plan's first m inputs (N - 1 for a tube policy, 1
    #: for the others) applied open loop from step k
    #: (:meth:`replay.engine.plant.Plant.realised_twists`) [m/s, rad/s]
    realised: F64 | None = None
    #: (d_max, 6) at a trigger of a tube policy near the goal (``trigger.actuation =
    #: "plant"``): the twists the plant realises when sent V = 0 from step k [m/s, rad/s]
    realised_rest: F64 | None = None
    #: (6, 6) at a trigger with ``mpc.actuation = "plant"``: the map from the commanded to
    #: the realised twist the OCP predicted with
    #: (:meth:`replay.engine.plant.Plant.actuation_map`)
    actuation_map: F64 | None = None
    #: (m, 6) at a trigger with ``mpc.joint_rate_limits``: the plant's joint rates per
    #: unit twist, whose limits the OCP kept (:meth:`replay.engine.plant.Plant.joint_rate_map`)
    rate_map: F64 | None = None
