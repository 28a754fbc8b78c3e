"""The built-in trigger policies (PAPER-NOTES item 1), registered in :mod:`replay.policy`.

- ``periodic``: the classic IBVS-MPC, d = 1 at every step.
- ``self``: the largest d in [1, N-1] for which (19) holds.
- ``self-first``: scan d = 1, 2, ... and stop at the first failure; d is the last d that
  held.
- ``fixed:K``: d = K (K <= N), the open-loop baseline.
- ``certified``: decides from the whole plan, not from the terms of (19) alone:
  :class:`~replay.stack.trigger.TriggerPolicy` runs :func:`replay.stack.certify.certify`
  with the scenario's xi model; :meth:`Certified.choose` is only the answer without a
  plan's tube (d = 1, uncertified).
- ``event``: ``certified``, plus the engine's per-frame monitor between triggers
  (:mod:`replay.engine.engine`): a trigger as soon as the features leave the tube.

When (19) holds for no candidate, the self policies take d = 1 (the decision is then
uncertified: no guarantee from (20)).
"""

from __future__ import annotations

from dataclasses import dataclass

from replay.errors import ConfigError
from replay.stack.trigger import readings
from replay.types import TriggerTerms


@dataclass(frozen=True)
class Periodic:
    """d = 1 at every step: the classic IBVS-MPC."""

    def choose(self, terms: TriggerTerms) -> int:
        return 1


@dataclass(frozen=True)
class Largest:
    """The largest d in [1, N-1] for which (19) holds."""

    def choose(self, terms: TriggerTerms) -> int:
        return readings(terms)[0]


@dataclass(frozen=True)
class First:
    """The last d before the first failure of (19), scanning d = 1, 2, ..."""

    def choose(self, terms: TriggerTerms) -> int:
        return readings(terms)[1]


@dataclass(frozen=True)
class Fixed:
    """d = K at every trigger."""

    k: int

    def choose(self, terms: TriggerTerms) -> int:
        return self.k


@dataclass(frozen=True)
class Certified:
    """The ``certified`` policy (:mod:`replay.stack.certify`; the trigger gives it the plan)."""

    def choose(self, terms: TriggerTerms) -> int:
        return 1


def _no_parameter(name: str, k: int | None) -> None:
    if k is not None:
        raise ConfigError(f"policy '{name}' takes no parameter")


def periodic(k: int | None, horizon: int) -> Periodic:
    """d = 1 at every step."""
    _no_parameter("periodic", k)
    return Periodic()


def largest(k: int | None, horizon: int) -> Largest:
    """The ``self`` policy."""
    _no_parameter("self", k)
    return Largest()


def first(k: int | None, horizon: int) -> First:
    """The ``self-first`` policy."""
    _no_parameter("self-first", k)
    return First()


def fixed(k: int | None, horizon: int) -> Fixed:
    """The ``fixed:K`` policy; K in [1, N]."""
    if k is None or not 1 <= k <= horizon:
        raise ConfigError(f"policy 'fixed:{k}': K must be in [1, N = {horizon}]")
    return Fixed(k)


def certified(k: int | None, horizon: int) -> Certified:
    """The ``certified`` policy."""
    _no_parameter("certified", k)
    return Certified()


def event(k: int | None, horizon: int) -> Certified:
    """The ``event`` policy: the certified schedule (the engine adds the monitor)."""
    _no_parameter("event", k)
    return Certified()
