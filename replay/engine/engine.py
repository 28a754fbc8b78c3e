"""The engine: one closed loop of the controller stack against any plant.

Algorithm 1 of the paper, per step k:

1. the plant shows its observation (the image is needed only at a trigger);
2. at a trigger instant k_i: the VTA tracks the features (with the prediction
   s_hat(k_i | k_{i-1}) as its search window; at k = 0 the scenario's s(0); a call the
   plant made ahead with the same tracker and prediction is taken as it is:
   :mod:`replay.engine.track_ahead`), the OCP
   is solved from them (warm-started from the previous plan shifted by k_i - k_{i-1};
   with ``mpc.actuation = "plant"`` its model moves the camera with the plant's
   :meth:`~replay.engine.plant.Plant.actuation_map` at k_i),
   and the policy decides d_i;
3. the input V*(k_i + j | k_i), j = k - k_i, is applied during [k, k+1); the next
   trigger is k_i + d_i. Where the plant knows what the robot really received (a real
   robot's twist topic, the recorded command of a log), the step records it too. Beyond
   the plan's N inputs, and from the trigger on when the decision holds still
   (``Decision.hold``, the certified policy's hold phase), the input is V = 0; the
   prediction then stays where the last applied input left it (f(s, 0) = s).

The ``event`` policy adds a monitor (:attr:`Engine.monitor`, a cheap tracker in a small
window around the prediction) on every step between triggers of a certified interval: when
the measured features leave the tube, ``||s_mon(k) - s_hat(k|k_i)|| > beta_j + eps_trk``
(the certificate's beta_j bounds the true features, eps_trk the tracker's error), or the
monitor loses a point, the step triggers at once (the VTA and the MPC), with a
``monitor_trigger`` event.

Failures are events, never crashes: a tracker loss fills the lost points from the
prediction (when there is one) and forces d = 1; with nothing to solve from, the input
is zero and the next step triggers again; a failed solve applies the MPC's fallback
(the shifted previous plan, else zero velocity) with d = 1.

Recording, replay and the kinematic sweeps all run this one loop: only the plant and
the sinks change, so a replay can reproduce a recording exactly.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from time import perf_counter
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from replay.config.scenario import Scenario
from replay.engine.plant import Plant
from replay.engine.summary import RunResult, SummaryAccumulator
from replay.errors import ConfigError
from replay.stack.certify import model_z, plan_at_rest, tube_centre
from replay.stack.mpc.base import Mpc
from replay.stack.residual import tracker_bound
from replay.stack.scene import Scene, estimate_depths
from replay.stack.tracking.base import Tracker
from replay.stack.trigger import TriggerPolicy
from replay.types import (
    F64,
    Decision,
    Event,
    EventKind,
    Observation,
    Plan,
    StepRecord,
    TrackedAhead,
    TrackResult,
)


class Sink(Protocol):
    """Receives every step as it is made (a log writer, a history list, a progress bar)."""

    def add_step(self, rec: StepRecord, obs: Observation) -> None: ...


class HistorySink:
    """Keeps every :class:`StepRecord` in memory (tests, sweeps, small runs)."""

    def __init__(self) -> None:
        self.records: list[StepRecord] = []

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        self.records.append(rec)


class StepWriter(Protocol):
    """What a :class:`WriterSink` writes to (``replay.log.LogWriter``)."""

    def add_step(self, rec: StepRecord, image: NDArray[np.uint8] | None = None) -> None: ...


class WriterSink:
    """Writes every step to a log writer, with the frame (a recording) or without (a
    replay trace)."""

    def __init__(self, writer: StepWriter, frames: bool) -> None:
        self.writer = writer
        self.frames = frames

    def add_step(self, rec: StepRecord, obs: Observation) -> None:
        self.writer.add_step(rec, obs.image if self.frames else None)


@dataclass
class StageTimes:
    """Where a run's wall time went [ms], filled by :meth:`Engine.run` (and by the replay
    around it) when passed: ``observe`` (the plant, frame decode included), ``decide``
    (the trigger policy), ``summary`` (the run's accumulator), ``sinks`` (per sink class
    name), and ``setup``/``finish`` (before and after the loop, by the caller). Tracking,
    solving and decoding are the steps' own ``ms`` figures (in the :class:`RunResult`)."""

    observe: float = 0.0
    decide: float = 0.0
    summary: float = 0.0
    setup: float = 0.0
    finish: float = 0.0
    sinks: dict[str, float] = field(default_factory=dict)


@dataclass
class Loop:
    """The loop's state between steps: the current plan, its decision, the next trigger."""

    plan: Plan | None = None
    k_plan: int = 0
    next_trigger: int = 0
    inputs_used: int = 0  # the plan's inputs applied before V = 0 (0 while holding)
    decision: Decision | None = None  # the decision of the current interval
    times: StageTimes | None = None
    ahead_calls: int = 0  # VTA calls taken from the plant's tracked_ahead
    ahead_ms: float = 0.0  # their time (spent in the process that made them) [ms]
    #: the states the event policy's current tube is around, where they are not the
    #: plan's (its rollout under the plant's realised twists:
    #: :func:`replay.stack.certify.tube_centre`)
    centre: F64 | None = None

    def adopt(self, k: int, plan: Plan | None, decision: Decision | None) -> None:
        """The trigger at step ``k`` made ``plan`` (None: nothing to solve from) and
        ``decision``: the plan :func:`predicted_at` follows from now on, and how many of
        its inputs are applied (none while holding). The next trigger is k + d (k + 1
        without a decision)."""
        self.plan, self.k_plan = plan, k
        self.next_trigger = k + (decision.d if decision is not None else 1)
        if plan is not None and decision is not None:
            self.decision = decision
            self.inputs_used = 0 if decision.hold else plan.inputs.shape[0]


class Engine:
    """The controller stack (tracker, MPC, trigger policy) for one scenario."""

    def __init__(
        self, scenario: Scenario, tracker: Tracker, mpc: Mpc, policy: TriggerPolicy, scene: Scene
    ) -> None:
        self.scenario = scenario
        self.tracker = tracker
        self.mpc = mpc
        self.policy = policy
        #: the scene of the run (the target's geometry for the estimated depths)
        self.scene = scene
        #: the event policy's per-frame monitor (None: no monitor)
        self.monitor: Tracker | None = None

    @property
    def z_star(self) -> F64:
        """The depths [m] of the target's points at the desired pose (the scene's)."""
        return self.scene.z_star

    def run(
        self,
        plant: Plant,
        steps: int,
        sinks: Sequence[Sink] = (),
        stop: Callable[[], bool] = lambda: False,
        times: StageTimes | None = None,
    ) -> RunResult:
        """Run ``steps`` steps (fewer if ``stop()`` turns true or the plant runs out);
        ``times``: filled with the wall time of each stage (:class:`StageTimes`)."""
        acc = SummaryAccumulator(self.scenario, self.z_star)
        loop = Loop(times=times)
        names = [type(sink).__name__ for sink in sinks]
        sink_ms = [0.0] * len(sinks)
        for k in range(steps):
            if stop():
                acc.note(f"stopped early at step {k} of {steps}")
                break
            t0 = perf_counter()
            need = k == loop.next_trigger or self.monitoring(k, loop)
            obs = plant.observe(k, need_image=need)
            t1 = perf_counter()
            if obs.k < 0:  # the plant has no more steps (a log that ends)
                break
            rec = self.step(k, obs, loop, plant)
            t2 = perf_counter()
            acc.add_step(rec, obs)
            t3 = t_sink = perf_counter()
            for i, sink in enumerate(sinks):
                sink.add_step(rec, obs)
                t4 = perf_counter()
                sink_ms[i] += (t4 - t_sink) * 1e3
                t_sink = t4
            if times is not None:
                times.observe += (t1 - t0) * 1e3
                times.summary += (t3 - t2) * 1e3
        if times is not None:
            for name, ms in zip(names, sink_ms, strict=True):
                times.sinks[name] = times.sinks.get(name, 0.0) + ms
        result = acc.result()
        result.vta_calls_ahead, result.vta_ms_ahead = loop.ahead_calls, loop.ahead_ms
        return result

    def estimated_depths(self, measured: F64) -> F64:
        """``mpc.depth = "estimated"``: the depths [m] by PnP on the target's geometry from
        the measured features [px] (:func:`replay.stack.scene.estimate_depths`), z* where
        PnP fails."""
        z = estimate_depths(self.scene, measured, self.scenario.camera.focal_px)
        return self.z_star.copy() if z is None else z

    def _model_depths(self, obs: Observation, measured: F64, plant: Plant,
                      ahead: TrackedAhead | None) -> F64 | None:
        """The depths the model uses at a trigger [m]: the plant's measured ones (known),
        PnP on the target's geometry from the measured features (estimated: the reader
        process's when it tracked this call ahead, the same function of the same
        features), none (unknown: the model's z*)."""
        depth = self.scenario.mpc.depth
        if depth == "estimated":
            if ahead is not None and ahead.depths is not None:
                return ahead.depths
            return self.estimated_depths(measured)
        if depth == "known" and obs.depths is None:
            raise ConfigError(f"mpc.depth = 'known' needs measured depths, and the "
                              f"{plant.name} plant gives none (use --depth unknown)")
        return obs.depths if depth == "known" else None

    def step(self, k: int, obs: Observation, loop: Loop, plant: Plant) -> StepRecord:
        """One step of Algorithm 1 (see the module docstring)."""
        events = list(obs.events)
        triggered = k == loop.next_trigger
        monitor: TrackResult | None = None
        if not triggered and self.monitoring(k, loop):
            monitor, left = self.monitor_step(k, obs, loop)
            if left:
                events.append(Event(EventKind.MONITOR_TRIGGER, left))
                triggered = True
        track = measured = depths = realised = rest = act_map = rate_map = None
        plan: Plan | None = None
        decision: Decision | None = None
        if triggered:
            predicted = self._predicted(k, loop)
            ahead = accept(obs, self.tracker, predicted)
            track = self.tracker.track(obs, predicted) if ahead is None else ahead.result
            if ahead is not None:
                loop.ahead_calls += 1
                loop.ahead_ms += track.ms
            measured = fill_lost(track, predicted)
            if not track.ok:
                why = f": {track.reason}" if track.reason else ""
                events.append(Event(EventKind.TRACKER_LOSS, f"{track.status}, "
                                    f"{sum(track.valid)} of {len(track.valid)} points{why}"))
            if measured is None:
                events.append(Event(EventKind.NO_MEASUREMENT, "nothing to solve from, zero input"))
                loop.adopt(k, None, None)
            else:
                depths = self._model_depths(obs, measured, plant, ahead)
                warm, shift = loop.plan, k - loop.k_plan
                if self.scenario.mpc.actuation == "plant":
                    act_map = plant.actuation_map(k)
                if self.scenario.mpc.joint_rate_rows:
                    rate_map = plant.joint_rate_map(k)
                plan = self.mpc.solve(measured, depths, warm=warm, shift=max(shift, 1),
                                      actuation=act_map, rates=rate_map)
                t0 = perf_counter()
                realised, rest = self._realised(k, plan, plant, depths)
                decision = self.policy.decide(plan, depths, realised, rest)
                if self.monitor is not None:  # the event policy's monitor follows the tube
                    loop.centre = tube_centre(plan, rest if decision.hold else realised,
                                              model_z(self.scenario, depths, self.z_star),
                                              self.scenario)
                if loop.times is not None:
                    loop.times.decide += (perf_counter() - t0) * 1e3
                if not plan.success:
                    events.append(Event(EventKind.SOLVER_FAILURE,
                                        f"{plan.status} (fallback {plan.fallback})"))
                if not plan.success or not track.ok:
                    decision = force_d1(decision)
                loop.adopt(k, plan, decision)
        command = self._command(k, loop)
        applied = plant.apply(k, command)
        received = plant.recorded_command(k)
        return StepRecord(
            k=k,
            t_ns=obs.t_ns,
            triggered=triggered,
            command=command,
            track=track,
            measured=measured,
            depths=depths,
            plan=plan,
            decision=decision,
            applied=applied,
            truth=obs.truth,
            decode_ms=obs.decode_ms,
            events=tuple(events),
            received=None if received is None else np.asarray(received, dtype=float).copy(),
            monitor=monitor,
            realised=realised,
            realised_rest=rest,
            actuation_map=act_map,
            rate_map=rate_map,
        )

    def _realised(self, k: int, plan: Plan, plant: Plant,
                  depths: F64 | None) -> tuple[F64 | None, F64 | None]:
        """The plant's realised twists with ``trigger.actuation = "plant"``: for the plan's
        inputs, the first N - 1 for a tube policy (its certificate's interval), the first
        alone for the others (their logs keep it, so that a periodic training run
        calibrates the model on what the robot realised; a rollout costs about a
        millisecond a step); and, for a tube policy within ``eps_goal`` of s* or, with
        ``trigger.rest = "hold"``, where its plan rests (:func:`plan_at_rest`), for
        ``d_max`` steps of V = 0 (a hold's); None where not asked or not known."""
        sc = self.scenario
        if sc.trigger.actuation != "plant":
            return None, None
        model = self.policy.xi_model
        rows = plan.inputs.shape[0] - 1 if model is not None else 1
        got = _rows(plant.realised_twists(k, plan.inputs[:max(rows, 1)]))
        rest = None
        err = float(np.linalg.norm(plan.states[0] - np.asarray(sc.target.desired_features)))
        if model is not None and (err <= sc.trigger.eps_goal or (
                sc.trigger.rest == "hold" and plan_at_rest(
                    plan, sc, model, got, model_z(sc, depths, self.z_star)))):
            rest = plant.realised_twists(k, np.zeros((sc.trigger.d_max, 6)))
        return got, _rows(rest)

    def monitoring(self, k: int, loop: Loop) -> bool:
        """A step inside a certified interval of the event policy (its monitor runs)."""
        dec = loop.decision
        return (self.monitor is not None and dec is not None and dec.certificate is not None
                and loop.plan is not None and k != loop.next_trigger and k > loop.k_plan)

    def monitor_step(self, k: int, obs: Observation, loop: Loop) -> tuple[TrackResult, str]:
        """The monitor's measurement and why it left the tube ("" while inside)."""
        assert self.monitor is not None and loop.decision is not None  # by monitoring()
        cert = loop.decision.certificate
        assert cert is not None
        predicted = self._predicted(k, loop)
        if loop.centre is not None:  # the tube's own centre (the realised rollout)
            predicted = loop.centre[min(k - loop.k_plan, loop.centre.shape[0] - 1)]
        mon = self.monitor.track(obs, predicted)
        if predicted is None or not mon.ok:
            return mon, f"monitor lost the features ({mon.status})"
        j = min(k - loop.k_plan, len(cert.beta) - 1)
        err = float(np.linalg.norm(np.asarray(mon.features) - predicted))
        # the tracker's bound at this frame (by its view, where the model has a table)
        eps = cert.eps_trk
        model = self.policy.xi_model
        if model is not None and model.eps_view:
            sc = self.scenario
            eps = tracker_bound(model, np.asarray(mon.features, dtype=float),
                                np.asarray(sc.target.desired_features),
                                (sc.mpc.u_bounds, sc.mpc.v_bounds))
        bound = cert.beta[j] + eps
        if err > bound:
            return mon, f"||s_mon - s_hat|| = {err:.3g} px > beta_{j} + eps_trk = {bound:.3g} px"
        return mon, ""

    def _predicted(self, k: int, loop: Loop) -> F64 | None:
        return predicted_at(k, loop, self.scenario.target.initial_features)

    def _command(self, k: int, loop: Loop) -> F64:
        if loop.plan is None:
            return np.zeros(6)
        j = k - loop.k_plan
        if j >= loop.inputs_used:
            return np.zeros(6)
        return np.asarray(loop.plan.inputs[j], dtype=float).copy()


def predicted_at(k: int, loop: Loop, initial: ArrayLike) -> F64 | None:
    """s_hat(k | k_i): the loop's plan state at step k (V = 0 after the inputs it uses, so
    the prediction then stays: f(s, 0) = s); at k = 0 the initial features s(0) [px]."""
    if k == 0:  # the first search window: the scenario's initial features s(0)
        return np.asarray(initial, dtype=float)
    if loop.plan is None:
        return None
    j = min(k - loop.k_plan, loop.inputs_used)
    return loop.plan.states[j] if j < loop.plan.states.shape[0] else None


def token(tracker: Tracker) -> int:
    """The token of ``tracker`` in a :class:`TrackedAhead` (the same in a forked child)."""
    return id(tracker)


def accept(obs: Observation, tracker: Tracker, predicted: F64 | None) -> TrackedAhead | None:
    """``obs.tracked_ahead`` if it is the call ``tracker.track(obs, predicted)`` would be
    (the same tracker, a prediction of the same bytes), else None
    (:mod:`replay.engine.track_ahead`)."""
    ahead = obs.tracked_ahead
    if ahead is None or ahead.tracker != token(tracker) or not tracker.image_only:
        return None
    mine = None if predicted is None else np.asarray(predicted, dtype=np.float64).tobytes()
    return ahead if mine == ahead.predicted else None


def _rows(x: F64 | None) -> F64 | None:
    """``x`` as (m, 6) float64 twists, None as None."""
    return None if x is None else np.asarray(x, dtype=np.float64).reshape(-1, 6)


def fill_lost(track: TrackResult, predicted: F64 | None) -> F64 | None:
    """Tracked features with lost points taken from the prediction, shifted by the mean
    offset (measured - predicted) of the points that were tracked; None if impossible."""
    s = np.asarray(track.features, dtype=float).copy()
    bad = ~np.repeat(np.asarray(track.valid, dtype=bool), 2) | ~np.isfinite(s)
    if not bad.any():
        return s
    if predicted is None:
        return None
    pred = np.asarray(predicted, dtype=float).reshape(-1, 2)
    good = ~bad.reshape(-1, 2).any(axis=1)
    shift = (s.reshape(-1, 2)[good] - pred[good]).mean(axis=0) if good.any() else np.zeros(2)
    s[bad] = (pred + shift).reshape(-1)[bad]
    return s


def force_d1(dec: Decision) -> Decision:
    """The decision of a trigger whose plan failed or whose tracker lost points: d = 1,
    uncertified, no hold, and no certificate (a lost point is filled from the prediction,
    so the tube's beta_0 = eps_trk does not bound its error: nothing is claimed)."""
    from dataclasses import replace

    return replace(dec, d=1, certified=False, hold=False, certificate=None)
