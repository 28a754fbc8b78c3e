"""Tracking ahead: a log replay's VTA calls made by the reader process, before the engine
asks for them (a replay on two CPUs).

In a replay that reproduces its recording, the engine tracks each recorded trigger frame
with the prediction the recording used: the previous recorded plan's state at the step
(:func:`replay.engine.engine.predicted_at`, here on the recorded plans and decisions),
s(0) at step 0. The reader process (:class:`replay.log.reader_process.ReaderProcess`)
has the frame and the recorded records before the engine gets them, so it makes that
call itself (:class:`TrackRecordedTriggers`, the child's ``work``) while the engine
solves the previous step. The engine takes the result in place of its own call only when
its tracker is the one the child used and its own prediction has the same bytes
(:func:`replay.engine.engine.accept`): the call it would have made, of a tracker whose
output depends on the frame and the prediction alone (``Tracker.image_only``). Where the
replay departs from the recording (another policy, other weights, a divergence), the
predictions differ and the engine tracks as always: the result of a replay never depends
on this, only its speed.

With ``mpc.depth = "estimated"`` the child also computes the PnP depths of the features
that call measured (``depths``, :meth:`replay.engine.engine.Engine.estimated_depths`), the
engine's own function of the same features.

The VTA times of such a call are the reader process's (its wall and CPU time of the
call, at that process's priority); ``RunResult.vta_calls_ahead`` counts them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from replay.engine.engine import Loop, fill_lost, predicted_at, token
from replay.log import LoggedStep, decode_image
from replay.stack.tracking.base import Tracker
from replay.types import F64, Observation, TrackedAhead


class TrackRecordedTriggers:
    """The reader child's work: at each recorded trigger step, ``tracker`` on its frame
    with the recording's prediction (module docstring); None at the other steps. Its
    :class:`~replay.engine.engine.Loop` follows the recorded plans and decisions as the
    engine's follows its own, and the prediction is the engine's rule on it. ``depths``:
    the engine's depth estimate of measured features, made here too (None: not made)."""

    def __init__(self, tracker: Tracker, initial: ArrayLike,
                 depths: Callable[[F64], F64] | None = None) -> None:
        self.tracker = tracker
        self.depths = depths
        self.token = token(tracker)
        self.initial = np.asarray(initial, dtype=float)
        self.loop = Loop()

    def __call__(self, st: LoggedStep) -> TrackedAhead | None:
        rec, loop = st.record, self.loop
        if not rec.triggered:
            return None
        pred = predicted_at(st.k, loop, self.initial)
        image = decode_image(st)
        out = None
        if image is not None:
            res = self.tracker.track(Observation(st.k, st.t_ns, image=image), pred)
            measured = fill_lost(res, pred) if self.depths is not None else None
            z = None if measured is None or self.depths is None else self.depths(measured)
            out = TrackedAhead(self.token, None if pred is None else pred.tobytes(), res, z)
        loop.adopt(st.k, rec.plan, rec.decision)
        return out
