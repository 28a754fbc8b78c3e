"""The audits' input: one run's history plus the per-frame audit tracking.

A history is a sequence of :class:`replay.types.StepRecord`. Step ``k`` holds the
``command`` applied during ``[k, k+1)``; at a trigger ``k_i`` it also holds the features
the MPC used, the plan (``plan.states[j] = s_hat(k_i+j|k_i)``, ``plan.inputs[j] =
V*(k_i+j|k_i)``) and the decision ``d_i`` (inputs ``j = 0..d_i-1`` run open loop, the
next trigger is at ``k_i + d_i``).

The *audit tracking* is the same tracker run on every frame, stored apart and never
counted as a VTA call: ``audit_features[k]`` is ``s_k`` [px], NaN where lost. Simulated
logs also carry the true projection and depths (``truth_features``, ``truth_depths``), and so
does the trace of a real robot's bag with a pose topic (``truth_source`` says which truth).

The input that moved the robot during ``[k, k+1)`` is :attr:`AuditInput.inputs`: the input
it *received* (``StepRecord.received``, ``/cmd/received``: a real robot's twist topic, or
the recorded command under a shadow replay) where the log has one, else the command.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from replay.config.scenario import Scenario
from replay.stack.certify import interval_twists, realised_rollout
from replay.types import F64, StepRecord
from verify.errors import VerifyError


@dataclass(frozen=True)
class AuditInput:
    """Everything an audit reads; every audit is a pure function of it. The derived
    arrays (commands, inputs, intervals, ...) are computed once (``cached_property``):
    an audit reads them at every step."""

    scenario: Scenario
    records: tuple[StepRecord, ...]
    audit_features: F64  # (steps, 2n) [px], NaN where lost
    truth_features: F64 | None  # (steps, 2n) [px] or None (real robot)
    truth_depths: F64 | None  # (steps, n) [m] or None
    z_star: F64  # (n,) desired depths [m]
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.records)

    @functools.cached_property
    def triggers(self) -> tuple[int, ...]:
        """Indices ``k_i`` of the triggered steps."""
        return tuple(i for i, r in enumerate(self.records) if r.triggered)

    @functools.cached_property
    def intervals(self) -> tuple[tuple[int, int], ...]:
        """``(k_i, d_i)`` for every trigger with a plan and a decision: d from the log, cut
        at the next trigger (the event policy's monitor can trigger before k_i + d)."""
        trig = [i for i, r in enumerate(self.records) if r.triggered]
        nxt = dict(itertools.pairwise(trig))
        out = []
        for i, r in enumerate(self.records):
            if r.triggered and r.plan is not None and r.decision is not None:
                d = int(r.decision.d)
                out.append((i, min(d, nxt[i] - i) if i in nxt else d))
        return tuple(out)

    @functools.cached_property
    def commands(self) -> F64:
        """Applied inputs ``V_k``, ``(steps, 6)`` [m/s, rad/s]."""
        return np.array([np.asarray(r.command, dtype=float).reshape(6) for r in self.records])

    @functools.cached_property
    def received(self) -> F64 | None:
        """Received inputs ``(steps, 6)`` [m/s, rad/s] (NaN where not known), or None when
        no step has one."""
        return _rows([r.received for r in self.records], 6)

    @functools.cached_property
    def inputs(self) -> F64:
        """The input that moved the robot at each step ``(steps, 6)`` [m/s, rad/s]: the
        received one where known, else the command (module docstring)."""
        rec, cmd = self.received, self.commands
        return cmd if rec is None else np.where(np.isfinite(rec), rec, cmd)

    @functools.cached_property
    def realised(self) -> F64 | None:
        """The twists the plant's kinematic model realised at each step ``(steps, 6)`` [m/s,
        rad/s]: row ``k - k_i`` of the last trigger's realised twists
        (``trigger.actuation = "plant"``; those for V = 0 in a hold), NaN where unknown
        (past them, or before the first trigger); None when no trigger has them."""
        if not any(r.realised is not None or r.realised_rest is not None
                   for r in self.records):
            return None
        out = np.full((self.steps, 6), np.nan)
        cur: F64 | None = None
        k_i = 0
        for k, r in enumerate(self.records):
            if r.triggered:  # a hold applies V = 0: what the plant realises for it
                cur, k_i = interval_twists(r), k
            if cur is not None and k - k_i < cur.shape[0]:
                out[k] = cur[k - k_i]
        return out

    @functools.cached_property
    def model_inputs(self) -> F64:
        """The twists the certificate's model (5) is driven with at each step ``(steps,
        6)`` [m/s, rad/s]: with ``trigger.actuation = "plant"`` the plant's realised twists
        where the log has them, else the commands."""
        real = self.realised if self.scenario.trigger.actuation == "plant" else None
        return self.commands if real is None else np.where(np.isfinite(real), real,
                                                           self.commands)

    @functools.cached_property
    def certificate_depths(self) -> F64:
        """The depths the certificate's model uses at each step ``(steps, n)`` [m]: with
        ``trigger.actuation = "plant"``, inside a trigger's interval the depths of its
        realised rollout (:func:`replay.stack.certify.realised_rollout`: they move with
        the twists), else :attr:`model_depths` (z* for unknown depth)."""
        sc = self.scenario
        base = self.model_depths if sc.mpc.model_depth else np.broadcast_to(
            self.z_star, (self.steps, self.z_star.size))
        out = np.array(base, dtype=float)
        if sc.trigger.actuation != "plant":
            return out
        for k_i, d_i in self.intervals:
            r = self.records[k_i]
            twists = interval_twists(r)
            if r.plan is None or twists is None:
                continue
            _, zs = realised_rollout(r.plan, twists, out[k_i], sc)
            n = min(d_i, zs.shape[0], self.steps - k_i)
            out[k_i:k_i + n] = zs[:n]
        return out

    @functools.cached_property
    def input_source(self) -> str:
        """Which inputs :attr:`inputs` holds, in one phrase."""
        n = sum(r.received is not None for r in self.records)
        if n == 0:
            return "commanded"
        rest = "" if n == self.steps else ", commanded elsewhere"
        return f"received (/cmd/received) at {n} of {self.steps} steps{rest}"

    @property
    def truth_source(self) -> str:
        """Where the ground truth comes from ("" without one): a bag trace's
        ``truth_source`` metadata (camera poses of its pose topic, the target), else the
        simulator."""
        if self.truth_features is None:
            return ""
        return self.meta.get("truth_source") or "simulator"

    @functools.cached_property
    def achieved(self) -> F64 | None:
        """Achieved camera twists ``(steps, 6)`` (NaN where not measured), or None."""
        return _rows([r.applied.achieved if r.applied is not None else None
                      for r in self.records], 6)

    @functools.cached_property
    def model_depths(self) -> F64:
        """Depths the known-depth model uses at each step ``(steps, n)`` [m]: the depths
        logged at the last trigger (held between triggers), z* before the first one."""
        out = np.empty((self.steps, self.z_star.size))
        cur = self.z_star
        for k, r in enumerate(self.records):
            if r.triggered and r.depths is not None:
                cur = np.asarray(r.depths, dtype=float).reshape(-1)
            out[k] = cur
        return out


def _stack_truth(records: Sequence[StepRecord], attr: str, width: int) -> F64 | None:
    return _rows([getattr(r.truth, attr) if r.truth is not None else None for r in records],
                 width)


def _rows(rows: Sequence[F64 | None], width: int) -> F64 | None:
    """Rows ``(len, width)`` with NaN for None, or None when every row is None."""
    if all(x is None for x in rows):
        return None
    nan = np.full(width, np.nan)
    return np.array([nan if x is None else np.asarray(x, float).reshape(width) for x in rows])


def make_input(
    scenario: Scenario,
    records: Sequence[StepRecord],
    audit_features: ArrayLike,
    meta: Mapping[str, str] | None = None,
    z_star: ArrayLike | None = None,
) -> AuditInput:
    """Build an :class:`AuditInput`; the truth arrays come from ``records[k].truth``.

    ``z_star`` [m] defaults to :func:`replay.stack.scene.build_scene` of the scenario.
    Raises :class:`VerifyError` when the audit tracking does not match the records.
    """
    recs = tuple(records)
    feats = np.asarray(audit_features, dtype=float)
    n2 = len(scenario.target.desired_features)
    if feats.shape != (len(recs), n2):
        raise VerifyError(
            f"audit tracking has shape {feats.shape}, expected ({len(recs)}, {n2}) (steps, 2n)"
        )
    if z_star is None:
        from replay.stack.scene import build_scene

        zs = np.asarray(build_scene(scenario).z_star, dtype=float)
    else:
        zs = np.asarray(z_star, dtype=float).reshape(-1)
    return AuditInput(
        scenario=scenario,
        records=recs,
        audit_features=feats,
        truth_features=_stack_truth(recs, "features", n2),
        truth_depths=_stack_truth(recs, "depths", n2 // 2),
        z_star=zs,
        meta=dict(meta or {}),
    )
