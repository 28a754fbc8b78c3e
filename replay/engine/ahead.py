"""Tracking ahead: a log replay's VTA calls made by the reading process, before the engine
asks for them (a replay on two CPUs).

In a replay that reproduces its recording, the engine tracks each recorded trigger frame
with the prediction the recording used: the previous recorded plan's state at the step
(:meth:`replay.engine.engine.Engine._predicted`, here on the recorded plans and decisions),
s(0) at step 0. The reading process (:class:`replay.log.aside.ReadAside`) has the frame
and the recorded records before the engine gets them, so it can make that call itself
(:class:`TrackAhead`, the child's ``work``) while the engine solves the previous step. The
engine then takes the result in place of its own call only when its tracker is the one
the child used and its own prediction has the same bytes (:func:`accept`): the call it
would have made, of a tracker whose output depends on the frame and the prediction alone
(``Tracker.image_only``). Where the replay departs from the recording (another policy,
other weights, a divergence), the predictions differ and the engine tracks as always: the
result of a replay never depends on this, only its speed.

The VTA times of such a call are the reading process's (its wall and CPU time of the
call, at the reading process's priority); ``RunResult.vta_calls_ahead`` counts them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from replay.log import LoggedStep, decode_image
from replay.stack.tracking.base import Tracker
from replay.types import F64, Observation, Plan, TrackedAhead


def token(tracker: Tracker) -> int:
    """The token of ``tracker`` in a :class:`TrackedAhead` (the same in a forked child)."""
    return id(tracker)


class TrackAhead:
    """The reading child's work: at each recorded trigger step, ``tracker`` on its frame
    with the recording's prediction (module docstring); None at the other steps."""

    def __init__(self, tracker: Tracker, initial: ArrayLike) -> None:
        self.tracker = tracker
        self.token = token(tracker)
        self.initial = np.asarray(initial, dtype=float)
        self.plan: Plan | None = None
        self.k_plan = 0
        self.inputs_used = 0

    def predicted(self, k: int) -> F64 | None:
        """The recording's prediction at step k (as the engine makes it from its plan)."""
        if k == 0:
            return self.initial
        if self.plan is None:
            return None
        j = min(k - self.k_plan, self.inputs_used)
        return self.plan.states[j] if j < self.plan.states.shape[0] else None

    def __call__(self, st: LoggedStep) -> TrackedAhead | None:
        rec = st.record
        if not rec.triggered:
            return None
        pred = self.predicted(st.k)
        image = decode_image(st)
        out = None
        if image is not None:
            res = self.tracker.track(Observation(st.k, st.t_ns, image=image), pred)
            out = TrackedAhead(self.token, None if pred is None else pred.tobytes(), res)
        self.plan, self.k_plan = rec.plan, st.k
        if rec.plan is not None and rec.decision is not None:
            self.inputs_used = 0 if rec.decision.hold else rec.plan.inputs.shape[0]
        return out


def accept(obs: Observation, tracker: Tracker, predicted: F64 | None) -> TrackedAhead | None:
    """``obs.tracked_ahead`` if it is the call ``tracker.track(obs, predicted)`` would be
    (the same tracker, a prediction of the same bytes), else None."""
    ahead = obs.tracked_ahead
    if ahead is None or ahead.tracker != token(tracker) or not tracker.image_only:
        return None
    mine = None if predicted is None else np.asarray(predicted, dtype=np.float64).tobytes()
    return ahead if mine == ahead.predicted else None
