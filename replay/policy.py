"""The trigger policy interface and registry: how many inputs of a plan run open loop.

A policy is a :class:`Policy` (``choose(terms) -> d``) built by a :class:`PolicyFactory`
registered in :data:`POLICIES` under its name (third-party packages: entry point group
``stibvs.policies``). A name with a ``:`` takes one positive integer parameter, named
after the colon: ``fixed:K`` is used as ``fixed:3``. The scenario's ``[trigger] policy``,
``--policy`` and ``--help`` all read this registry.

This module imports nothing of the stack: the built-ins are registered by module path
(their code is in :mod:`replay.stack.policies`), so the scenario validation and the
commands' ``--help`` can list them without loading numpy's consumers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from replay.errors import ConfigError
from replay.registry import Registry

if TYPE_CHECKING:  # numpy is not needed to list or check policy names (--help)
    from replay.types import TriggerTerms


class Policy(Protocol):
    """Chooses d in [1, N] from every term of (19) of one plan."""

    def choose(self, terms: TriggerTerms) -> int: ...


class PolicyFactory(Protocol):
    """Builds a policy: ``k`` is the name's parameter (None without one), ``horizon`` N.

    An out-of-range ``k`` is a :class:`~replay.errors.ConfigError`."""

    def __call__(self, k: int | None, horizon: int) -> Policy: ...


POLICIES: Registry[PolicyFactory] = Registry("policy", "stibvs.policies")
POLICIES.add("periodic", "replay.stack.policies:periodic",
             "d = 1 at every step: the classic IBVS-MPC")
POLICIES.add("self", "replay.stack.policies:largest",
             "the largest d in [1, N-1] for which (19) holds (else d = 1, uncertified)")
POLICIES.add("self-first", "replay.stack.policies:first",
             "scan d = 1, 2, ... and keep the last d before (19) first fails")
POLICIES.add("fixed:K", "replay.stack.policies:fixed",
             "d = K (1 <= K <= N) at every trigger: the open-loop baseline")
POLICIES.add("certified", "replay.stack.policies:certified",
             "tube certificates along the plan (approach, hold with V = 0; needs an xi model)")
POLICIES.add("event", "replay.stack.policies:event",
             "certified, plus a per-frame monitor that triggers when the features leave the tube")


@dataclass(frozen=True)
class PolicySpec:
    """A policy as a scenario names it: the registered name and its parameter."""

    name: str  # as registered: "self", "fixed:K"
    k: int | None = None

    def __str__(self) -> str:
        """The text of the scenario and the log: ``self``, ``fixed:3``."""
        return self.name if self.k is None else f"{self.name.split(':')[0]}:{self.k}"


def policy_names() -> list[str]:
    """Every policy name as ``--help`` shows it (``fixed:K`` for a parameterised one)."""
    return POLICIES.names()


def not_a_policy() -> str:
    """What a bad policy name is told: ``is not a policy (periodic, self, ...)``."""
    return f"is not a policy ({', '.join(policy_names())}; K a positive integer)"


def parse_policy(text: object, where: str) -> PolicySpec:
    """The :class:`PolicySpec` of ``text`` ("self", "fixed:3"), or a one-line
    :class:`ConfigError` naming ``where`` and the installed policies."""
    if isinstance(text, str):
        names = POLICIES.names()
        if text in names and ":" not in text:
            return PolicySpec(text)
        base, sep, arg = text.partition(":")
        param = next((n for n in names if sep and n.partition(":")[0] == base
                      and n.partition(":")[2]), None)
        if param is not None and arg.isdigit() and int(arg) >= 1:
            return PolicySpec(param, int(arg))
    raise ConfigError(f"{where} = {text!r} {not_a_policy()}")


def make_policy(spec: PolicySpec, horizon: int) -> Policy:
    """The policy ``spec`` for horizon N = ``horizon``."""
    return POLICIES.get(spec.name)(spec.k, horizon)
