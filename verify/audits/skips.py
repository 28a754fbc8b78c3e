"""The ``skips`` audit: every skip (a trigger with d > 1) carries a certificate.

A d = 1 trigger skips nothing (it is the periodic baseline); what a guarantee must cover
is each interval the controller runs open loop. The figures are the run metric of
:func:`replay.engine.summary.run_metric` (``calls``, ``skips``, ``uncertified_skips``,
``certified_steps_share``), the same numbers the record and replay summaries print, so
the audit, the gate and the comparison cannot disagree with them. It fails when a skip
has no certificate: the rule for ``certified`` and ``event``; for ``fixed:K`` (which
skips by construction) it says that its skips are unguarded.
"""

from __future__ import annotations

from replay.engine.summary import run_metric, uncertified_skip
from replay.types import Row
from verify.audits.result import AuditResult
from verify.history import AuditInput


def audit_skips(inp: AuditInput) -> AuditResult:
    """Every trigger with d > 1 certified (module docstring); the steps of those that are
    not, with their d."""
    m = run_metric(inp.records)
    bad = [k for k, rec in enumerate(inp.records) if uncertified_skip(rec)]
    rows = tuple[Row, ...](
        {"step": k, "d": dec.d, "policy": dec.policy}
        for k in bad if (dec := inp.records[k].decision) is not None)
    first = f"; first at step {bad[0]} (d = {rows[0]['d']})" if bad else ""
    numbers = {k: float(v) for k, v in m.to_dict().items() if isinstance(v, int | float)}
    return AuditResult(
        name="skips", passed=not bad,
        summary=(f"{m.uncertified_skips} of {m.skips} skips (d > 1) uncertified{first}; "
                 f"{m.calls} calls in {m.steps} steps, {m.certified_steps_share:.1%} of the "
                 "steps inside a certified interval"),
        numbers=numbers, steps=tuple(bad), rows=rows, source="log")
