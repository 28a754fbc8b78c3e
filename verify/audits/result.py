"""The typed result every audit returns; the report and the gate both read it."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from replay.types import Row


class Verdict(StrEnum):
    """An audit's verdict; the value is what tables and JSON show."""

    PASS = "pass"
    FAIL = "fail"


@dataclass(frozen=True)
class AuditResult:
    """One audit of one history.

    ``passed`` is the verdict, ``numbers`` the figures behind it (name -> value, units in
    the name's suffix, e.g. ``max_residual_px``), ``steps`` the steps involved (e.g. where a
    bound was violated), ``rows`` an optional per-interval or per-step table, and
    ``source`` where the error figures came from ("tracked", "ground truth", "log").
    """

    name: str
    passed: bool
    summary: str
    numbers: dict[str, float] = field(default_factory=dict)
    steps: tuple[int, ...] = ()
    rows: tuple[Row, ...] = ()
    source: str = ""

    @property
    def verdict(self) -> Verdict:
        return Verdict.PASS if self.passed else Verdict.FAIL


@dataclass(frozen=True)
class PhaseTable:
    """The trigger reduction by phase of one history: a table, not an audit (it has no
    verdict: how the saving splits between transient and converged phase is a fact of the
    run, not a condition of the theory). ``numbers`` as in :class:`AuditResult`, ``rows``
    the histogram of d."""

    summary: str
    numbers: dict[str, float] = field(default_factory=dict)
    rows: tuple[Row, ...] = ()
